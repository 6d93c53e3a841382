# A 90-degree crossing from the right. With z up, heading 0 (+x) has +y on its left, so the
# intruder starts on the -y side and flies heading 90 deg (+y). Flown straight, both would be at
# (2400, 0, 1000) at t = 80 s.
format: 1
name: crossing
description: Intruder crossing from the right at 90 degrees, 25 m/s, 200 m zone, meeting near (2400, 0, 1000) at t = 80 s
duration_s: 240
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
  - id: crosser
    center_m: [2400, -2000, 1000]
    speed_mps: 25
    heading_deg: 90
    radius_m: 200
