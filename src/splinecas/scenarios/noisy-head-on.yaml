# The paper's head-on encounter told through ADS-B-like surveillance.
format: 1
name: noisy-head-on
description: Head-on intruder at 18 m/s known only through ADS-B-like reports (15 m, 1.5 m/s, 1 s, 0.5 s latency, 5 % dropouts)
duration_s: 240
aircraft: aerosonde
ownship:
  position_m: [0, 10, 1000]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: line
  start_m: [0, 10, 1000]
  heading_deg: 0
  speed_mps: 30
obstacles:
  - id: intruder1
    center_m: [3000, 10, 1000]
    speed_mps: 18
    heading_deg: 180
    radius_m: 150
surveillance:
  update_s: 1.0
  position_sigma_m: 15
  altitude_sigma_m: 10
  velocity_sigma_mps: 1.5
  latency_s: 0.5
  range_m: 8000
  dropout_probability: 0.05
  seed: 7
planner:
  replan_s: 2
