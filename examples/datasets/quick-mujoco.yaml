# A small, quick dataset on the CPU MuJoCo backend (for trying the pipeline end to end):
#   gmmloco gen-dataset --config examples/datasets/quick-mujoco.yaml --out runs/quick.h5
# Every key is optional; the defaults are in stages/dataset/defaults.py (commands: thesis Table A.1).
# Command-line options (--num-trajectories, --duration, ...) override this file.
num_trajectories: 8
duration: 10.0        # s recorded per trajectory (50 Hz)
backend: mujoco       # drake is the default (thesis 3.1); mujoco is faster
workers: 2
warmup: 1.5           # s simulated before recording (trot in place, ramp to the first command)
commands:
  vel_range: 0.25     # m/s, narrower than Table A.1's 0.35 for a gentler first dataset
  yaw_rate_range: 0.6 # rad/s
