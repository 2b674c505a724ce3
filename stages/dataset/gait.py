"""Trot gait sequencer with velocity-adapted contact timing (thesis 3.1, stage 1).

A trot cycle is four segments: pair A (FL, RR) swings, all four feet stand, pair B (FR, RL) swings,
all four stand. The swing time is fixed; the double-support time shrinks linearly with the commanded
speed (``|v_xy| + yaw_lever * |yaw rate|``), so the stance (duty) time adapts to the command: slow
commands give long four-foot support, fast ones a nearly pure trot. A segment's duration is chosen
when it starts, so a changing command never makes a foot jump between stance and swing.

Times are seconds of simulation time; feet order FL, FR, RL, RR.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: swing[seg, foot]: True where the foot swings in that segment.
SWING_TABLE = np.array(
    [
        [True, False, False, True],  # pair A: FL + RR
        [False, False, False, False],
        [False, True, True, False],  # pair B: FR + RL
        [False, False, False, False],
    ]
)


@dataclass(frozen=True)
class GaitParams:
    swing_time: float = 0.2  # s
    double_support_max: float = 0.08  # s, at zero commanded speed
    double_support_min: float = 0.02  # s, at ``speed_ref`` and above
    speed_ref: float = 0.35  # m/s
    yaw_lever: float = 0.25  # m, converts yaw rate to a foot speed


class TrotGait:
    """Segment-based trot clock. Call :meth:`advance` with the current time before querying."""

    def __init__(self, params: GaitParams, t0: float = 0.0):
        self.p = params
        self.seg = 3  # start in double support, pair A lifts first
        self.seg_start = t0
        self.seg_dur = params.double_support_max

    def double_support(self, cmd: np.ndarray) -> float:
        """Double-support time (s) for command ``cmd`` = (vx, vy, yaw rate, height)."""
        speed = float(np.hypot(cmd[0], cmd[1]) + self.p.yaw_lever * abs(cmd[2]))
        frac = min(1.0, speed / self.p.speed_ref)
        return self.p.double_support_max - frac * (self.p.double_support_max - self.p.double_support_min)

    def _duration(self, seg: int, cmd: np.ndarray) -> float:
        return self.p.swing_time if seg in (0, 2) else self.double_support(cmd)

    def stance_time(self, cmd: np.ndarray) -> float:
        return self.p.swing_time + 2 * self.double_support(cmd)

    def advance(self, t: float, cmd: np.ndarray) -> None:
        while t >= self.seg_start + self.seg_dur - 1e-9:
            self.seg_start += self.seg_dur
            self.seg = (self.seg + 1) % 4
            self.seg_dur = self._duration(self.seg, cmd)

    def schedule(self, horizon_end: float, cmd: np.ndarray) -> list[tuple[float, float, int]]:
        """(start, end, segment) from the current segment until ``horizon_end`` (future durations use ``cmd``)."""
        out = [(self.seg_start, self.seg_start + self.seg_dur, self.seg)]
        seg, end = self.seg, self.seg_start + self.seg_dur
        while end < horizon_end:
            seg = (seg + 1) % 4
            d = self._duration(seg, cmd)
            out.append((end, end + d, seg))
            end += d
        return out

    def contacts_at(self, times: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        """Planned contact [len(times), 4] (bool) at future ``times``."""
        sched = self.schedule(float(np.max(times)) + 1e-6, cmd)
        out = np.ones((len(times), 4), bool)
        for k, t in enumerate(times):
            for start, end, seg in sched:
                if start - 1e-9 <= t < end - 1e-9:
                    out[k] = ~SWING_TABLE[seg]
                    break
        return out

    def contact_now(self) -> np.ndarray:
        return ~SWING_TABLE[self.seg]

    def swing_phase(self, t: float) -> np.ndarray:
        """Per foot: swing progress in [0, 1] if swinging now, else -1."""
        out = -np.ones(4)
        if self.seg in (0, 2):
            progress = np.clip((t - self.seg_start) / self.seg_dur, 0.0, 1.0)
            out[SWING_TABLE[self.seg]] = progress
        return out

    def next_touchdown(self, t: float, cmd: np.ndarray) -> np.ndarray:
        """Per foot: time (s, absolute) of the end of its current or next swing."""
        sched = self.schedule(t + 2.5 * (self.p.swing_time + self.p.double_support_max), cmd)
        out = np.full(4, np.nan)
        for _start, end, seg in sched:
            for f in range(4):
                if SWING_TABLE[seg, f] and np.isnan(out[f]):
                    out[f] = end
        return out

    def next_liftoff(self, t: float, cmd: np.ndarray) -> np.ndarray:
        """Per foot: start time (s) of its next swing (the current one's start if swinging)."""
        sched = self.schedule(t + 2.5 * (self.p.swing_time + self.p.double_support_max), cmd)
        out = np.full(4, np.nan)
        for start, _end, seg in sched:
            for f in range(4):
                if SWING_TABLE[seg, f] and np.isnan(out[f]):
                    out[f] = start
        return out
