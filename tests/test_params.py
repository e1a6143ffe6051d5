"""Robot parameters and --robot overrides."""

import math

import pytest

from khepera.params import RobotParams, parse_overrides


def test_defaults_are_the_nominal_khepera():
    p = RobotParams()
    assert p.wheel_diameter == 0.015 and p.axle_length == 0.053
    assert p.wheel_speed_per_unit == pytest.approx(0.008)  # 1 pulse / 10 ms at 0.08 mm/pulse


def test_overrides_apply_the_handicap_keys():
    p = parse_overrides(["wheel_gain_left=0.7", "wheel_gain_right=1.1", "wheel_diameter=0.016",
                         "axle_length=0.05", "motor_noise=0", "ir_noise=0.05"])
    assert (p.wheel_gain_left, p.wheel_gain_right) == (0.7, 1.1)
    assert p.axle_length == 0.05 and p.motor_noise == 0 and p.ir_noise == 0.05
    # a bigger wheel travels further per pulse and per speed unit
    assert p.wheel_travel_per_pulse == pytest.approx(0.00008 * 16 / 15)
    assert p.wheel_speed_per_unit == pytest.approx(0.008 * 16 / 15)


@pytest.mark.parametrize("item, words", [
    ("nonsense=1", "unknown key 'nonsense'"),
    ("wheel_gain_left", "expected KEY=VALUE"),
    ("axle_length=abc", "not a valid float"),
    ("axle_length=-0.05", "axle_length"),
    ("motor_noise=nan", "not a finite number"),
    ("ir_rays=2.5", "not a valid int"),
    ("ir_model=magic", "ir_model"),
])
def test_bad_overrides_are_one_line_errors(item, words):
    with pytest.raises(ValueError) as info:
        parse_overrides([item])
    msg = str(info.value)
    assert words in msg and "\n" not in msg


def test_to_dict_round_trips():
    p = RobotParams(wheel_gain_left=0.7, ir_cone=math.radians(20))
    assert RobotParams(**p.to_dict()) == p
