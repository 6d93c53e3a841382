# A nearly head-on intruder (heading 175 deg, 22 m/s horizontal) climbing at 4 m/s from 300 m
# below the ownship. Flown straight, they meet horizontally near (2100, 0) at t = 70 s with the
# intruder 20 m below the ownship's altitude (it reaches 1000 m at t = 75 s).
format: 1
name: climbing-intruder
description: Near head-on intruder climbing at 4 m/s through the ownship's altitude from 300 m below, 150 m zone, meeting near t = 70 s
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
  - id: climber
    center_m: [3634, -134, 700]
    speed_mps: 22             # horizontal speed
    heading_deg: 175
    climb_mps: 4              # extension key: vertical speed
    radius_m: 150
