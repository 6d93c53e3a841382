# A waypoint route flown at 30 m/s ground speed in a steady 8 m/s wind, past a static obstacle.
format: 1
name: windy-waypoints
description: "Waypoint route at 30 m/s ground speed in a steady 8 m/s wind from the south-west, past a 150 m static obstacle near the first leg"
duration_s: 240
aircraft: aerosonde
ownship:
  position_m: [0, 0, 1000]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: waypoints
  points_m: [[0, 0, 1000], [3000, 0, 1000], [3000, 3000, 1100], [6000, 3000, 1100]]
  speed_mps: 30
obstacles:
  - id: tower
    center_m: [1800, 60, 1000]
    radius_m: 150
wind:
  velocity_mps: [5.7, 5.7, 0]
  turbulence: none
  seed: 3
planner:
  replan_s: 5
