# Thesis 4.4 "Slalom" (Fig. 28), closed-loop MPC: three boxes in a line with 0.75 m gaps (two of
# 0.5 m x 0.5 m, then one of 0.4 m x 0.4 m) and six goals beside them, visited in the order
# top-middle, bottom-right, top-right, bottom-middle, top-left, bottom-left. Our placement: boxes along
# x at x = -1.25, 0, 1.2 (y = 0), goals 0.7 m above (+y) / below (-y) the box centres; the robot starts
# below the gap between the first two boxes, facing +y. MPC overrides of 4.4: Table A.14 weights,
# knee point offset -0.2 m, rectangle tolerance 0.2, no mid goal; AR VAE, 2 s horizon, 70 iterations.
name: Slalom
description: slalom around three boxes through six goals (closed-loop MPC scenario)
thesis: "4.4"
vae: autoregressive
horizon_s: 2.0
iterations: 70
start:
  pose: standing
  xy: [-0.625, -1.2]
  yaw: 1.5707963
goals:
  sequence:
    - [0.0, 0.7]
    - [1.2, -0.7]
    - [1.2, 0.7]
    - [0.0, -0.7]
    - [-1.25, 0.7]
    - [-1.25, -0.7]
  reach_tolerance: 0.15
obstacles:
  rectangles:
    - {center: [-1.25, 0.0], size: [0.5, 0.5]}
    - {center: [0.0, 0.0], size: [0.5, 0.5]}
    - {center: [1.2, 0.0], size: [0.4, 0.4]}
# Table A.14 has obs_avoid_additional 1e4 and goal_pos_end 9600. Ours, measured with the path-distance
# goal below (delay 15): 2e4 / 2e4 reached 5.0 of the 6 goals in 45 s on average over 14 H100 seeds
# (bench/results/h100-sweep-*.md), the table's weights 4.0 over 4. With the 24.7 M-step policy, on the
# 2-core CPU, seeds 0-3: 4e4 / 4e4 reached 6, 7, 7, 6 goals (the sequence wraps) with 0, 0, 0, 1 collision
# events; 2e4 / 2e4 reached 5 and 6 (seeds 0, 1) with 8 and 0. With the 284 M-step policy (shipped), 4e4 / 4e4
# reached 5, 6, 6, 6 goals with 0, 0, 0, 2 collision events. The 45 s leave little slack: the shortest
# path through the six goals is 12.6 m (>= 0.26 m/s needed, the dataset's commands reach 0.35 m/s).
# obs_rect_tol 0.25 leaves less free width in the 0.75 m gaps than the body points need (0.25 m vs
# 0.32 m): over 4 CPU seeds it reached 4.5 goals, and in one run the robot went back and forth in a gap.
weights:
  obs_avoid_additional: 40000
  step_obs_avoid_feet: 8000
  indbias_slip: 7200000
  goal_pos_end: 40000
  goal_pos_mid: 0
  goal_pos_end_steps: 1200
tolerances:
  obs_rect_tol: 0.2
# our addition: the end-goal rewards use the path distance around the boxes (grown by 0.25 m) instead
# of the straight line, which has a local minimum in front of the middle box (stages/plan/navigation.py)
goal_distance:
  metric: geodesic
collision:
  knee_offset: [-0.2, 0.0]
# thesis 4.4 ran each scenario 3 times per simulated delay 0, 7 and 15 steps: gmmloco eval --mpc --delay D
mpc:
  duration_s: 45.0
  replan_steps: 50
