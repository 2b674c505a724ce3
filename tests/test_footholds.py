"""Foothold adaptation: planned stances moved off hole edges, swings blended, planted feet kept."""

import numpy as np
import pytest

from stages.execute.footholds import adapt, best_shift, clearance_of, signed_distance
from stages.execute.scene import Circle, Rect

STRIPS = (Rect(1.0, -0.2, 1.0, 0.2), Rect(1.0, 0.2, 1.0, 0.2))  # holes |y| in [0.1, 0.3], x in [0.5, 1.5]


def test_signed_distance_of_rotated_rectangles_and_circles():
    r = Rect(0.0, 0.0, 2.0, 1.0, yaw=np.pi / 2)  # 1 m along x, 2 m along y after the turn
    assert signed_distance(r, np.array([0.0, 0.0])) == pytest.approx(-0.5)
    assert signed_distance(r, np.array([0.8, 0.0])) == pytest.approx(0.3)
    assert signed_distance(r, np.array([0.5 + 0.3, 1.0 + 0.4])) == pytest.approx(0.5)  # off a corner
    assert signed_distance(Circle(1.0, 1.0, 0.5), np.array([1.0, 2.0])) == pytest.approx(0.5)
    assert clearance_of((), np.zeros((3, 2))).tolist() == [np.inf] * 3


def test_best_shift_is_the_smallest_move_to_the_clearance_or_the_best_reachable():
    offs = np.stack(np.meshgrid(*[np.arange(-0.06, 0.0601, 0.005)] * 2, indexing="ij"), -1).reshape(-1, 2)
    offs = offs[np.linalg.norm(offs, axis=-1) <= 0.06 + 1e-9]
    offs = offs[np.argsort(np.linalg.norm(offs, axis=-1), kind="stable")]
    # 2 cm from the edge of the strip between the holes (y = 0.08): moved 5 cm towards the strip centre
    d = best_shift(STRIPS, (), np.array([1.0, 0.08]), 0.07, offs)
    assert d == pytest.approx([0.0, -0.05], abs=1e-9)
    # far from any hole: not moved
    assert best_shift(STRIPS, (), np.array([0.0, 0.0]), 0.07, offs).tolist() == [0.0, 0.0]
    # the strip centre has clearance 0.1 at most: asking for 0.12 gives the centre, the best reachable
    d = best_shift(STRIPS, (), np.array([1.0, 0.05]), 0.12, offs)
    assert d[1] == pytest.approx(-0.05, abs=1e-9) and abs(d[0]) < 1e-9
    # an obstacle on the way keeps the foot where it is when nothing better is free
    wall = (Rect(1.0, 0.0, 1.0, 0.17),)
    assert best_shift(STRIPS, wall, np.array([1.0, 0.08]), 0.07, offs).tolist() == [0.0, 0.0]


def test_adapt_moves_whole_stances_blends_swings_and_keeps_the_planted_foot():
    T = 60
    feet = np.zeros((T, 4, 3))
    feet[:, :, 0] = np.linspace(0.2, 1.4, T)[:, None]  # all feet walk along x at y = 0.08 (2 cm from a hole)
    feet[:, :, 1] = 0.08
    contact = np.zeros((T, 4))
    contact[0:10] = 1  # stance under way at the start: kept
    contact[20:30] = 1  # stance over the holes: moved
    contact[40:50] = 1
    stance_x = feet[:, 0, 0].copy()
    feet[20:30, :, 0] = stance_x[25]  # planted: the foot does not move during a stance
    feet[40:50, :, 0] = stance_x[45]
    out, stats = adapt(feet, contact, STRIPS, clearance=0.07, max_shift=0.06)
    dy = out[:, 0, 1] - feet[:, 0, 1]
    assert np.all(dy[0:10] == 0)  # the planted foot stays
    assert dy[20:30] == pytest.approx([-0.05] * 10)  # the whole stance moves by one shift
    assert dy[40:50] == pytest.approx([-0.05] * 10)
    assert np.all(np.diff(dy[9:21]) <= 1e-12) and dy[15] == pytest.approx(-0.05 * 6 / 11)  # the swing blends in
    assert np.all(out[..., 2] == feet[..., 2]) and np.all(out[..., 0] == feet[..., 0])
    assert stats["moved"] == 8 and stats["max_shift_m"] == pytest.approx(0.05)
    assert np.all(clearance_of(STRIPS, out[20:30, :, :2]) >= 0.07 - 1e-9)
    # nothing to do without holes or when switched off
    for kw in ({"holes": ()}, {"holes": STRIPS, "clearance": 0.0}):
        holes = kw.pop("holes")
        same, st = adapt(feet, contact, holes, **kw)
        assert np.array_equal(same, feet) and st["moved"] == 0


def test_negative_foothold_settings_are_refused():
    from stages.errors import UsageError
    from stages.execute.stage import check_config, default_config

    cfg = default_config()
    check_config(cfg)
    cfg["footholds"]["max_shift"] = -0.01
    with pytest.raises(UsageError, match="footholds"):
        check_config(cfg)
