# Thesis 4.4 "Crosswalk", closed-loop MPC: the Step Crosswalk holes (same reading as
# step_crosswalk.yaml), now between the start at the origin and a goal at x = 2 (walking towards +x);
# the second goal is the start. Holes span x in [0.5, 1.5]. MPC overrides as in slalom.yaml.
name: Crosswalk
description: cross the rotated crosswalk holes to x = 2 and come back (closed-loop MPC scenario)
thesis: "4.4"
vae: autoregressive
horizon_s: 2.0
iterations: 70
start:
  pose: standing
  xy: [0.0, 0.0]
  yaw: 0.0
goals:
  sequence:
    - [2.0, 0.0]
    - [0.0, 0.0]
  reach_tolerance: 0.15
step_obstacles:
  rectangles:
    - {center: [1.0, -1.0], size: [1.0, 0.2]}
    - {center: [1.0, -0.6], size: [1.0, 0.2]}
    - {center: [1.0, -0.2], size: [1.0, 0.2]}
    - {center: [1.0, 0.2], size: [1.0, 0.2]}
    - {center: [1.0, 0.6], size: [1.0, 0.2]}
    - {center: [1.0, 1.0], size: [1.0, 0.2]}
weights:
  obs_avoid_additional: 10000
  # Table A.14 has 8000; 2.5e4 is the 4.3 Step Crosswalk value. Measured (H100, delay 15, seeds 0/1):
  # 82 / 203 foot-in-hole steps in 45 s (bench/results/h100-sweep-slalom-crosswalk.md) instead of 393 with
  # 8000 (seed 0, bench/results/h100-execute.json)
  step_obs_avoid_feet: 25000
  indbias_slip: 7200000
  goal_pos_end: 9600
  goal_pos_mid: 0
  goal_pos_end_steps: 1200
tolerances:
  obs_rect_tol: 0.2
collision:
  # Ours: the hole potential uses the ellipsoid degrees of the normal rectangles (Table A.11: (2, 4, 6),
  # weights (1, 1, 3)) instead of the step-obstacle ones ((2, 4), (1, 1)). For a 1 m x 0.2 m hole with
  # the 0.15 tolerance, (2, 4) leaves the hole's corners almost free: the potential is 0.02 at a corner
  # and 0.17 at 1 cm inside the long edge 3 cm from the end (0.33 and 0.56 with (2, 4, 6)); the strip
  # centres between holes stay at 0 either way. The tracking-caused contacts were there: feet 0-2 cm
  # inside a hole corner at the entry, the reference foot 1-3 cm outside. Measured (2-core CPU, delay
  # 15, the 284 M-step policy, seeds 0-3): foot-in-hole steps 49, 36, 89, 88 with (2, 4) and 3, 3, 4, 4
  # crossings; 0, 71, 36, 0 with (2, 4, 6) and 4 crossings in each run; with (2, 4, 6) and step_obs_rect_tol
  # 0.2: 0, 84, 0, 51 and 4, 4, 3, 3 crossings (more steps per crossing, so the tolerance stays 0.15).
  step_obs_rect_ells_expos: [2, 4, 6]
  step_obs_rect_ells_weights: [1.0, 1.0, 3.0]
  knee_offset: [-0.2, 0.0]
# thesis 4.4 ran each scenario 3 times per simulated delay 0, 7 and 15 steps: gmmloco eval --mpc --delay D
mpc:
  duration_s: 45.0
  replan_steps: 50
