# Thesis 4.3 "Wall Gap" (Fig. 24): two 0.6 m x 1.5 m walls with a 0.75 m gap between them. Our
# placement: the walls are 0.6 m thick in x (centred at x = -0.9) and 1.5 m long in y, the gap centred
# on y = 0, between the start range (x in [-0.2, 0.2]) and the goal range (x in [-2.1, -1.3]).
name: Wall Gap
description: pass through the 0.75 m gap between two walls
thesis: "4.3"
horizon_s: 6.0
iterations: {autoregressive: 200, spline: 150}
start:
  pose: standing
  xy: [0.0, 0.0]
  yaw: 3.14159265
  sample: {x: [-0.2, 0.2], y: [-0.5, 0.5]}
goals:
  end: [-1.7, 0.0]
  sample:
    end: {x: [-2.1, -1.3], y: [-0.5, 0.5]}
obstacles:
  rectangles:
    - {center: [-0.9, 1.125], size: [0.6, 1.5]}
    - {center: [-0.9, -1.125], size: [0.6, 1.5]}
