"""The plan stage (thesis 3.4, 4.3; Algorithms 1-2; Tables A.10-A.14).

Tasks are reward functions over decoded VAE trajectories; the solver is GMM variational inference.

- :mod:`stages.plan.gmmvi`     GMMVI (fixed K, fixed samples per component, Stein NG, trust region),
                               independent of robots.
- :mod:`stages.plan.rewards`   the reward terms (3.4.1-3.4.4, 3.4.6), their defaults and the runtime
                               task parameters.
- :mod:`stages.plan.scenario`  scenario files: schema, validation, built-ins in ``examples/scenarios``.
- :mod:`stages.plan.start`     start states: default standing pose or a dataset state.
- :mod:`stages.plan.planner`   the jitted planner (build once, call with new starts/goals/weights).
- :mod:`stages.plan.stage`     ``default_config()`` and ``run(...)`` used by ``gmmloco plan``; the plan
                               artifact writer/reader.
- :mod:`stages.plan.plot`      top-view PNGs (Fig. 20) and evaluation plots (Fig. 19).
- :mod:`stages.plan.testing`   stand-in latent models (test doubles, not trained VAEs).
"""
