"""``execute --mpc --realtime``: the planner runs beside a simulation that advances at wall-clock speed.

The MPC state machine (:mod:`stages.execute.mpc`) asks its driver when a plan is ready. Here the
optimisation runs in a worker thread (JAX releases the GIL while it computes) while the loop paces
every 50 Hz control step to the wall clock; a plan is applied at the first control step after it is
done, from its step d = steps elapsed since the state it started from: the true delay, as on the robot
(thesis 4.5). Steps that the simulation could not start on time (the loop itself slower than real
time) are counted as late; replan slots that pass while an optimisation is still running are counted
by the state machine as missed.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from stages.robot.constants import CONTROL_DT


class RealtimeDriver:
    def __init__(self, planner: Any, settings: Any, *, clock: Any = time.perf_counter, sleep: Any = time.sleep):
        self.planner = planner
        self.settings = settings
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gmmloco-planner")
        self._clock, self._sleep = clock, sleep
        self._t0: float | None = None
        self.late_steps = 0
        self.max_lag_s = 0.0

    def begin(self, state: Any) -> None:
        self._t0 = self._clock() - state.step * CONTROL_DT

    def tick(self, state: Any) -> None:
        """Wait until the wall clock reaches this control step (or count it late)."""
        if self._t0 is None:
            self.begin(state)
        lag = self._clock() - (self._t0 + state.step * CONTROL_DT)
        if lag < 0:
            self._sleep(-lag)
        elif lag > CONTROL_DT:
            self.late_steps += 1
            self.max_lag_s = max(self.max_lag_s, lag)

    def start(self, pending: Any, state: Any) -> None:
        pending.handle = self._pool.submit(self.planner.plan, pending.request)

    def poll(self, pending: Any, state: Any) -> tuple | None:
        fut = pending.handle
        return fut.result() if fut.done() else None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def stats(self) -> dict[str, Any]:
        return {"late_steps": int(self.late_steps), "max_lag_s": float(self.max_lag_s)}
