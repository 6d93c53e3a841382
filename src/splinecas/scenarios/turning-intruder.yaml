# An intruder that starts a 3 deg/s left turn towards the ownship's path 30 s into the run.
format: 1
name: turning-intruder
description: Intruder flying a parallel track 700 m to the left turns 3 deg/s towards the ownship at t = 30 s (the ownship is never told the turn)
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
  - id: turner
    center_m: [4000, 700, 1000]
    speed_mps: 25
    heading_deg: 180
    radius_m: 150
    manoeuvres:
      - {start_s: 30, duration_s: 15, turn_rate_deg_s: 3}
planner:
  replan_s: 2
