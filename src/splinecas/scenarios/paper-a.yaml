# Paper, section V-A (the paper prints no numbers for it; these are chosen): the ownship starts
# 100 m above the reference line and converges to it; at t = 60 s, when the aircraft is about
# 1050 m (35 s) short of its edge, a static sphere pops up on the reference path.
format: 1
name: paper-a
description: Ownship starts 100 m above the reference line; a static 150 m obstacle on the path at x = 3000 m pops up at t = 60 s (paper, section V-A)
duration_s: 240
aircraft: aerosonde
ownship:
  position_m: [0, 0, 1100]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: line
  start_m: [0, 0, 1000]
  heading_deg: 0
  speed_mps: 30
obstacles:
  - id: popup
    center_m: [3000, 0, 1000]
    radius_m: 150
    appears_s: 60
planner:
  horizon_s: 100
  step_s: 0.2
  replan_s: 10
