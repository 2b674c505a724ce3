"""gen-dataset: Go2 reference walking motions from a gait -> SRBD MPC -> swing -> WBC stack (thesis 3.1).

Entry point: :func:`run` (``stages.dataset.generate.run``), with :func:`default_config`; the CLI is
``gmmloco gen-dataset``. Modules, in the order the data flows:

- ``commands``   random command schedule of Table A.1 (10 Hz loop, p = 0.06, 13-tick ramps, 14-tick wait)
- ``gait``       trot sequencer with speed-adapted double support (contact plan over the MPC horizon)
- ``mpc``        single-rigid-body convex MPC, sparse QP solved by OSQP (20 stages of 10 ms, 100 Hz)
- ``swing``      smooth-step swing trajectories, Raibert footholds
- ``wbc``        whole-body QP over the foot forces (exact foot tasks), torques within the Go2 limits
- ``dynamics``   MuJoCo-evaluated mass matrix, bias forces, foot Jacobians for the controller
- ``controller`` the four stages glued together: state + command -> joint torques (500 Hz)
- ``sim`` / ``sim_drake`` / ``drake_model``  CPU MuJoCo and Drake backends (Drake gets an explicit URDF)
- ``rollout``    one trajectory: warm-up, 15 s at 50 Hz in the dataset layout, fall filter
- ``quality``    velocity / yaw-rate / height RMSE, slip
- ``store``      resumable parts folder and the compact dataset artifact
- ``generate``   worker processes or Ray tasks, resume, quality report -> the artifact
- ``layout``     the HDF5 layout and the reader every later stage uses (``open_dataset``)
"""

from typing import Any

__all__ = ["default_config", "run"]


def __getattr__(name: str) -> Any:
    """Lazy: readers of the layout (``stages.dataset.layout``) do not import the controller stack."""
    if name == "run":
        from stages.dataset.generate import run

        return run
    if name == "default_config":
        from stages.dataset.defaults import default_config

        return default_config
    raise AttributeError(f"module 'stages.dataset' has no attribute {name!r}")
