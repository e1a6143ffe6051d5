"""Differential-drive kinematics against hand-computed answers."""

import math

import numpy as np
import pytest

from khepera.interface import check_speed
from khepera.kinematics import (
    displacement,
    integrate,
    inverse_arc,
    odometry,
    target_vector,
    wrap_angle,
)


def test_straight_line():
    x, y, th = integrate((1.0, 2.0, math.pi / 2), 0.1, 0.1, 2.0)
    assert (x, y, th) == pytest.approx((1.0, 2.2, math.pi / 2))


def test_spin_in_place():
    axle = 0.053
    x, y, th = integrate((0.0, 0.0, 0.0), -0.01, 0.01, 1.0, axle)
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-15)
    assert th == pytest.approx(0.02 / axle)


def test_quarter_circle():
    # right wheel faster: left turn on a circle of radius R centred at (0, R)
    axle, R, w = 0.05, 0.2, 0.5
    vl, vr = w * (R - axle / 2), w * (R + axle / 2)
    x, y, th = integrate((0, 0, 0), vl, vr, (math.pi / 2) / w, axle)
    assert (x, y, th) == pytest.approx((R, R, math.pi / 2))


def test_wrap_angle_range():
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    a = wrap_angle(np.array([0.0, 2 * math.pi, -3 * math.pi]))
    assert a == pytest.approx([0.0, 0.0, math.pi])



def test_wrap_angle_of_one_angle_is_the_array_rule_bit_for_bit():
    rng = np.random.default_rng(0)
    edges = [k * math.pi + e for k in range(-6, 7) for e in (0.0, 1e-16, -1e-16, 4e-16)]
    values = [*rng.normal(0, 5, 2000), *rng.uniform(-1e6, 1e6, 200), *edges, 0.0, -0.0,
              math.inf, -math.inf, math.nan]
    with np.errstate(invalid="ignore"):
        arr = wrap_angle(np.array(values))
    one = np.array([wrap_angle(v) for v in values])
    assert arr.tobytes() == one.tobytes()
    assert isinstance(wrap_angle(1), float) and isinstance(wrap_angle(np.float64(1.0)), float)

def test_target_vector_and_displacement():
    u = target_vector((0.0, 0.0, math.pi / 2), (-1.0, 0.0))
    assert u == pytest.approx([1.0, math.pi / 2])  # to the robot's left
    v = displacement((1.0, 1.0, 0.0), (1.0, 0.9, 1.0))
    assert v == pytest.approx([0.1, -math.pi / 2])
    assert displacement((0, 0, 0), (0, 0, 1.0)).tolist() == [0.0, 0.0]


@pytest.mark.parametrize("d, a", [(0.1, 0.0), (0.1, 0.5), (0.05, -1.2), (0.07, 2.5)])
def test_inverse_arc_reaches_the_target(d, a):
    vl, vr = inverse_arc(d, a, 1.024)
    x, y, _ = integrate((0, 0, 0), vl, vr, 1.024)
    assert target_vector((0, 0, 0), (x, y)) == pytest.approx([d, a])


def test_odometry_matches_integration():
    dx, dy, dth = odometry(1000, 1200, 0.00008)
    assert (dx, dy, dth) == pytest.approx(integrate((0, 0, 0), 0.08, 0.096, 1.0))


@pytest.mark.parametrize("bad", [1.5, float("nan"), float("inf"), "3", None, True, 128, -200])
def test_check_speed_rejects(bad):
    with pytest.raises(ValueError) as info:
        check_speed(bad, 127, "left speed")
    assert "left speed" in str(info.value)


def test_check_speed_accepts_integral_numbers():
    assert check_speed(np.int64(-20), 127) == -20
    assert check_speed(3.0, 127) == 3
