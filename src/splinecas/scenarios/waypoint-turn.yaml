# A waypoint reference: east to (3000, 0, 1000), a 90-degree left turn (heading 0 -> 90 deg),
# north to (3000, 3000, 1000), then a gentle climb (1.9 deg) to 1100 m: the Aerosonde's sustained
# climb at 30 m/s is only about 3.7 deg at full thrust, and after an avoidance it must also make
# up along-track lag, so a steeper leg would leave it thrust-limited. The corner fillet has
# the default radius 30^2 / (9.81 tan 20 deg) = 252 m, so the filleted path passes about 5 m from
# the centre of the static obstacle placed 200 m after the corner on the second leg.
format: 1
name: waypoint-turn
description: Waypoint path with a 90-degree left turn at (3000, 0, 1000); a static 120 m obstacle sits on the turn arc 200 m after the corner
duration_s: 260
aircraft: aerosonde
ownship:
  position_m: [0, 0, 1000]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: waypoints
  points_m:
    - [0, 0, 1000]
    - [3000, 0, 1000]
    - [3000, 3000, 1000]
    - [3000, 6000, 1100]
  speed_mps: 30
obstacles:
  - id: corner
    center_m: [3000, 200, 1000]
    radius_m: 120
