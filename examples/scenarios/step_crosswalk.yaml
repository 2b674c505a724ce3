# Thesis 4.3 "Step Crosswalk" (Fig. 22): 6 holes of 1 m x 0.2 m, 0.2 m apart, "a 90 degree rotated
# crosswalk". Our reading: the 1 m sides run along x (the walking direction), the holes are side by
# side in y (centres at y = +-0.2, +-0.6, +-1.0), spanning x in [-1.3, -0.3] in front of the start.
# (The MPC variant of 4.4 puts its goal at x = 2 "on the other side", which only fits this orientation.)
name: Step Crosswalk
description: cross six long holes (1 m x 0.2 m) laid out like a rotated crosswalk
thesis: "4.3"
horizon_s: 6.0
iterations: {autoregressive: 600, spline: 150}
start:
  pose: standing
  xy: [0.0, 0.0]
  yaw: 3.14159265
goals:
  end: [-1.6, 0.3]
  sample:
    end: {x: [-2.0, -1.0], y: [-1.5, 1.5]}
step_obstacles:
  rectangles:
    - {center: [-0.8, -1.0], size: [1.0, 0.2]}
    - {center: [-0.8, -0.6], size: [1.0, 0.2]}
    - {center: [-0.8, -0.2], size: [1.0, 0.2]}
    - {center: [-0.8, 0.2], size: [1.0, 0.2]}
    - {center: [-0.8, 0.6], size: [1.0, 0.2]}
    - {center: [-0.8, 1.0], size: [1.0, 0.2]}
weights:
  goal_pos_end: 13000
  step_obs_avoid_feet: 25000
