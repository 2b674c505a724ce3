"""The bounds every input is checked against, in one place (documented in ``docs/limits.md``).

They keep a typo from turning into an hour-long hang or a terabyte allocation: a value outside is a
:class:`~stages.errors.UsageError` (exit 2) naming the key, before anything is compiled or simulated.
The numbers are generous: the thesis's scenes are a few metres wide, plan 4-6 s with 5 x 50 samples and
run MPC for 45 s.
"""

from __future__ import annotations

#: seeds (``--seed``, ``--seeds``, config ``seed`` keys): numpy and JAX take any value in this range
MAX_SEED = 2**32 - 1
SEED_RULE = f"int [0, {MAX_SEED}]"

#: m: start, goals, obstacle and hole centres and sampling ranges lie within [-WORKSPACE_M, WORKSPACE_M]
#: in x and y; no obstacle or hole is larger than the workspace
WORKSPACE_M = 100.0
#: obstacles plus holes of one scene (a checkerboard counts its holes)
MAX_SHAPES = 1000
#: rows x cols of a checkerboard (half of the cells are holes)
MAX_CHECKER_CELLS = 2 * MAX_SHAPES
#: goals of a goals.sequence, and goals.sample.sequence.count
MAX_GOALS = 32

#: the longest planning horizon (s): every step of every sample is decoded and scored in memory
#: (60 s are 3 000 steps at 50 Hz)
MAX_HORIZON_S = 60.0
#: GMMVI iterations of one plan (the thesis uses 70-600)
MAX_ITERATIONS = 100_000
#: GMM components and samples per component of one plan
MAX_COMPONENTS = 100
MAX_SAMPLES = 10_000
#: components x samples x horizon steps of one iteration (each a decoded, scored trajectory step, a few
#: hundred bytes; the defaults are 5 x 50 x 300 = 75 000)
MAX_SAMPLE_STEPS = 10_000_000
#: the longest execute run (s): the log holds every 50 Hz step in memory (an hour is 180 000 steps)
MAX_DURATION_S = 3600.0
#: seeds of one eval
MAX_SEEDS = 100_000

#: nesting depth and node count of a YAML/JSON config or scenario file (aliases counted as expanded)
MAX_FILE_DEPTH = 64
MAX_FILE_NODES = 1_000_000
