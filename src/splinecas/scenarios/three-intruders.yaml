# Three intruders at once, each on a collision course with the ownship flying its reference
# (x = 30 t, y = 0, z = 1000): head-on meeting at t = 50 s (x = 1500), crossing from the left at
# 60 degrees (heading -60 deg) meeting at t = 85 s (x = 2550), and a faster one converging from
# behind-right (heading 20 deg, 40 m/s) meeting at t = 120 s (x = 3600).
format: 1
name: three-intruders
description: Head-on (t = 50 s), 60-degree crossing from the left (t = 85 s) and converging from behind-right (t = 120 s) intruders, 150 m zones
duration_s: 300
aircraft: aerosonde
ownship:
  position_m: [0, 0, 1000]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: line
  start_m: [0, 0, 1000]
  heading_deg: 0
  speed_mps: 30
obstacles:
  - id: head-on
    center_m: [2500, 0, 1000]
    speed_mps: 20
    heading_deg: 180
    radius_m: 150
  - id: crossing-left
    center_m: [1487.5, 1840.3, 1000]
    speed_mps: 25
    heading_deg: -60
    radius_m: 150
  - id: converging-behind-right
    center_m: [-910.5, -1641.7, 1000]
    speed_mps: 40
    heading_deg: 20
    radius_m: 150
