# Two aircraft flying splinecas meet head-on; each sees the other through ADS-B-like reports.
format: 1
name: equipped-head-on
description: Two splinecas-equipped Aerosondes head-on at 30 m/s on lines 60 m apart, 150 m zones, ADS-B-like surveillance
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
surveillance:
  update_s: 1.0
  position_sigma_m: 15
  altitude_sigma_m: 10
  velocity_sigma_mps: 1.5
  latency_s: 0.5
  seed: 11
traffic:
  - id: uav2
    aircraft: aerosonde
    start: {position_m: [5000, 60, 1000], speed_mps: 30, heading_deg: 180}
    reference: {kind: line, start_m: [5000, 60, 1000], heading_deg: 180, speed_mps: 30}
    radius_m: 150
planner:
  replan_s: 2
