"""eval: success rates of execute over many seeds, sampled scenes and generated scene families.

- :mod:`stages.eval.families`   procedural scene generators (random_obstacles, random_holes, random_mixed)
                                with a parameter schema and feasibility checks (:mod:`stages.geometry`).
- :mod:`stages.eval.jobs`       ``--scenario NAME|FILE|FAMILY`` x seeds -> jobs (one scene + start per seed).
- :mod:`stages.eval.runner`     one execute per job, in local worker processes or Ray tasks.
- :mod:`stages.eval.aggregate`  success of a run, the aggregate (Wilson interval, rates, percentiles).
- :mod:`stages.eval.store`      the finished-runs folder (resume) and the ``evaluation`` artifact.
- :mod:`stages.eval.report`     markdown summary and the PNG grid of top views.
- :mod:`stages.eval.stage`      ``run(...)``: resume, run, aggregate, write.
"""
