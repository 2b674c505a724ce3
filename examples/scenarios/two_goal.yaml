# Thesis 4.3 "2 Goal" (Fig. 26): no obstacles, a mid and an end goal; --eval samples them so that the
# path start -> mid -> end is at most 2 m long and every two of start, mid, end are >= 0.2 m apart.
name: 2 Goal
description: pass a mid goal at half the horizon, then reach the end goal
thesis: "4.3"
horizon_s: 6.0
iterations: {autoregressive: 200, spline: 150}
start:
  pose: standing
  xy: [0.0, 0.0]
  yaw: 0.0
goals:
  mid: [0.7, 0.5]
  end: [1.2, -0.2]
  sample:
    two_goals: {max_total: 2.0, min_leg: 0.2}
