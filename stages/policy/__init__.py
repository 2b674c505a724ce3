"""train-policy: the RL reference-tracking policy for the Go2 (thesis 3.3, 4.2), MJX + Brax PPO.

Modules: ``config`` (defaults, Tables A.5-A.9), ``reference`` (the policy's reference format, from
datasets and plans), ``model`` (MuJoCo models), ``obs`` (observations, Table A.4), ``rewards``
(Eqs. 28-30), ``randomize`` (Table A.5), ``env`` (the MJX env), ``wrappers`` (training wrappers),
``networks`` (Fig. A.3), ``train`` (PPO), ``store`` (the policy artifact, inference), ``runner``
(CPU MuJoCo tracking), ``evaluate`` (sim-to-sim metrics), ``plot``, ``compat`` (brax/JAX shim).
"""
