# Thesis 4.3 "Step Checkerboard" (Fig. 20). Geometry choices (the text gives cell size, board size and
# the goal range, not the board's placement): the 8 x 15 board of 0.15 m cells has its 8 rows along x
# (the walking direction, towards -x) and its near edge 0.3 m in front of the start; every second cell
# is a hole (60 holes). The robot starts standing at the origin facing -x.
name: Step Checkerboard
description: walk over a checkerboard of 0.15 m holes to a goal behind it (feet may not touch the holes)
thesis: "4.3"
horizon_s: 6.0
iterations: {autoregressive: 600, spline: 150}
start:
  pose: standing
  xy: [0.0, 0.0]
  yaw: 3.14159265
goals:
  end: [-1.5, 0.0]
  sample:
    end: {x: [-2.0, -1.0], y: [-1.5, 1.5]}
step_obstacles:
  checkerboard: {center: [-0.9, 0.0], cell: 0.15, rows: 8, cols: 15, yaw: 0.0, phase: 0}
weights:
  goal_pos_end: 13000
tolerances:
  step_obs_rect_tol: 0.05
