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
  knee_offset: [-0.2, 0.0]
mpc:
  duration_s: 45.0
  replan_steps: 50
  delays: [0, 7, 15]
  repeats: 3
