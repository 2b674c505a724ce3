# Thesis 4.4 "2 Goal", closed-loop MPC: two goals visited in turn; --eval (and the thesis, 10 draws per
# seed) samples them at least 0.45 m apart with a total path length <= 1.5 m. 10 s per execution.
# MPC overrides as in slalom.yaml.
name: 2 Goal MPC
description: reach two goals in turn (closed-loop MPC scenario)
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
    - [0.7, 0.2]
    - [0.4, -0.35]
  reach_tolerance: 0.15
  sample:
    sequence: {count: 2, max_total: 1.5, min_leg: 0.45}
weights:
  obs_avoid_additional: 10000
  step_obs_avoid_feet: 8000
  indbias_slip: 7200000
  goal_pos_end: 9600
  goal_pos_mid: 0
  goal_pos_end_steps: 1200
tolerances:
  obs_rect_tol: 0.2
collision:
  knee_offset: [-0.2, 0.0]
# thesis 4.4 ran each scenario 3 times per simulated delay 0, 7 and 15 steps: gmmloco eval --mpc --delay D
mpc:
  duration_s: 10.0
  replan_steps: 50
