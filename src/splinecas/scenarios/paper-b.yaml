# Paper, section V-B: a head-on intruder, then an overtaken one, on a level reference line.
format: 1
name: paper-b
description: Head-on intruder then an overtaken intruder, 200 m protection zones (paper, section V-B)
duration_s: 240
aircraft: aerosonde
ownship:
  position_m: [0, 10, 1000]
  speed_mps: 30
  heading_deg: 0
  flight_path_deg: 0
reference:
  kind: line
  start_m: [0, 10, 1000]
  heading_deg: 0
  flight_path_deg: 0
  speed_mps: 30
obstacles:
  - id: intruder1            # head-on: heading pi rad, 18 m/s
    center_m: [2000, 10, 1000]
    speed_mps: 18
    heading_deg: 180
    radius_m: 200
  - id: intruder2            # overtaken: heading 0 rad, 15 m/s
    center_m: [2100, 10, 1000]
    speed_mps: 15
    heading_deg: 0
    radius_m: 200
planner:                     # the paper's values
  horizon_s: 100
  step_s: 0.2
  replan_s: 10
