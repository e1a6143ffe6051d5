"""Motion of the simulated Khepera against the analytic answer, in both motion models."""

import math

import numpy as np
import pytest

from khepera.kinematics import integrate, wheel_speeds, wrap_angle
from khepera.params import RobotParams
from khepera.sim import Physics, Simulation

QUIET = RobotParams(motor_noise=0.0, ir_noise=0.0)
TOL = {"kinematic": 0.01, "dynamic": 0.05}  # relative tolerance of each model (the issue's)

WALL_WORLD = """
name = "box"
[bounds]
size = [0.6, 0.6]
"""


@pytest.fixture
def wall_world(tmp_path):
    path = tmp_path / "box.toml"
    path.write_text(WALL_WORLD)
    return path


def test_physics_parse():
    assert Physics.parse("kinematic") is Physics.KINEMATIC
    assert Physics.parse("DYNAMIC") is Physics.DYNAMIC
    with pytest.raises(ValueError, match="physics 'fast'"):
        Physics.parse("fast")


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_straight_drive(physics):
    with Simulation("open", physics, params=QUIET) as sim:
        sim.robot.drive(10, 10, 2.048)
        x, y, th = sim.robot.pose
        expected = 10 * 0.008 * 2.048  # 1 unit = 8 mm/s
        assert x == pytest.approx(expected, rel=TOL[physics])
        assert abs(y) < TOL[physics] * expected
        assert abs(th) < 0.02
        assert sim.time == pytest.approx(2.048)


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_spin_in_place(physics):
    with Simulation("open", physics, params=QUIET) as sim:
        sim.robot.drive(-5, 5, 1.024)
        x, y, th = sim.robot.pose
        expected = 2 * 5 * 0.008 * 1.024 / 0.053  # eq. of differential drive, axle 53 mm
        assert th == pytest.approx(expected, rel=TOL[physics])
        assert math.hypot(x, y) < 1e-3


def test_kinematic_arc_matches_integrate_with_handicap():
    p = QUIET.replace(wheel_gain_left=0.7, wheel_diameter=0.0165, axle_length=0.05)
    with Simulation("open", "kinematic", params=p) as sim:
        sim.robot.drive(12, 8, 1.024)
        vl, vr = wheel_speeds(p, 12, 8)
        expected = integrate((0.0, 0.0, 0.0), vl, vr, 1.024, 0.05)
        assert sim.robot.pose == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_encoders_count_true_wheel_travel(physics):
    with Simulation("open", physics, params=QUIET) as sim:
        robot = sim.robot
        robot.drive(10, 10, 1.024)
        left, right = robot.read_encoders()
        # 1 unit = 1 pulse per 10 ms tick
        assert left == pytest.approx(1024, rel=TOL[physics])
        assert right == pytest.approx(1024, rel=TOL[physics])
        travelled = robot.pose[0]
        assert 0.5 * (left + right) * QUIET.wheel_travel_per_pulse == pytest.approx(
            travelled, rel=0.01)
        robot.drive(0, 0, 0.5)  # let a dynamic robot come to rest
        robot.reset_encoders(5, -7)
        assert robot.read_encoders() == (5, -7)
        robot.drive(0, 0, 0.5)
        assert robot.read_encoders() == pytest.approx((5, -7), abs=1)


def test_bigger_wheel_travels_further_per_pulse():
    p = QUIET.replace(wheel_diameter=0.0165)  # 10 % bigger
    with Simulation("open", "kinematic", params=p) as sim:
        sim.robot.drive(10, 10, 1.024)
        assert sim.robot.read_encoders() == (1024, 1024)  # the host sees nominal pulses...
        assert sim.robot.pose[0] == pytest.approx(1.1 * 0.08192)  # ...the robot went 10 % further


def test_motor_noise_bounds_and_modes():
    p = RobotParams(motor_noise=0.1, ir_noise=0.0)
    for period in ("command", "tick"):
        with Simulation("open", "kinematic", params=p.replace(motor_noise_period=period),
                        seed=3) as sim:
            xs = []
            for _ in range(20):
                sim.robot.place(0.0, 0.0, 0.0)
                sim.robot.drive(10, 10, 1.024)
                xs.append(math.hypot(*sim.robot.pose[:2]))
            xs = np.array(xs) / 0.08192
            assert xs.min() >= 0.9 - 1e-9 and xs.max() <= 1.1 + 1e-9
            if period == "command":  # one draw per command: std 0.1 / sqrt(6) ~ 0.04
                assert 0.02 < xs.std() < 0.07
            else:  # 102 independent ticks average out: ~0.004
                assert 0.001 < xs.std() < 0.01


@pytest.mark.parametrize("bad", [128, -200, 1.5, float("nan"), float("inf"), "10", None, True])
def test_invalid_speeds_raise(bad):
    with Simulation("open", "kinematic", params=QUIET) as sim:
        with pytest.raises(ValueError, match="left speed"):
            sim.robot.set_speeds(bad, 0)
        with pytest.raises(ValueError, match="right speed"):
            sim.robot.set_speeds(0, bad)
        sim.robot.set_speeds(127, -127.0)  # integral floats are accepted
        with pytest.raises(ValueError, match="advance"):
            sim.advance(-1.0)


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_drive_into_wall_stops_at_contact(physics, wall_world):
    with Simulation(wall_world, physics, params=QUIET) as sim:
        robot = sim.robot
        assert sim.bounds == (-0.3, 0.3, -0.3, 0.3)
        robot.place(0.0, 0.1, 0.0)
        robot.drive(20, 20, 4.096)  # would travel 0.66 m, the wall is 0.27 m away
        x = robot.pose[0]
        assert x <= 0.3 - 0.0275 + 5e-4  # never passes the wall (dynamic: contact slop)
        assert x >= 0.3 - 0.0275 - 0.003  # ends within a few mm of it
        assert robot.blocked and robot.in_contact
        if physics == "kinematic":  # the wheels stall: encoders count only the travel made
            pulses = robot.read_encoders()[0]
            assert pulses * QUIET.wheel_travel_per_pulse == pytest.approx(x, abs=1e-4)
        # backing off works, and clears the contact
        robot.drive(-10, -10, 1.024)
        assert robot.pose[0] < x - 0.05 and not robot.in_contact
        if physics == "kinematic":  # (a dynamic robot touched the wall as it left)
            assert not robot.blocked


def test_kinematic_spin_against_wall_and_oblique_approach(wall_world):
    with Simulation(wall_world, "kinematic", params=QUIET) as sim:
        robot = sim.robot
        robot.place(0.0, 0.0, math.radians(30))
        robot.drive(20, 20, 10.0)
        x, y, _ = robot.pose
        assert sim.world.clearance(x, y) >= 0.0275 - 1e-6
        assert robot.blocked
        robot.drive(-10, 10, 1.0)  # turning on the spot at a wall is free
        assert not robot.blocked
        assert robot.pose[:2] == pytest.approx((x, y), abs=1e-12)


def test_place_teleports_and_keeps_encoders(wall_world):
    with Simulation(wall_world, "kinematic", params=QUIET) as sim:
        sim.robot.drive(10, 10, 1.0)
        enc = sim.robot.read_encoders()
        sim.robot.place(-0.1, 0.2, 1.0)
        assert sim.robot.pose == (-0.1, 0.2, 1.0)
        assert sim.robot.read_encoders() == enc
        with pytest.raises(ValueError, match="place"):
            sim.robot.place(float("nan"), 0, 0)


def _trajectory(physics, world, seed, steps):
    rng = np.random.default_rng(42)
    with Simulation(world, physics, params=RobotParams(), seed=seed) as sim:
        out = []
        for _ in range(steps):
            left, right = (int(v) for v in rng.integers(-20, 21, 2))
            sim.robot.drive(left, right, 1.024)
            out.append((*sim.robot.pose, *sim.robot.read_proximity(), *sim.robot.read_encoders(),
                        *[c for m in sim.movers for c in m.pose]))
        return np.array(out)


@pytest.mark.parametrize("physics,world,steps", [("kinematic", "arena", 40),
                                                 ("dynamic", "open", 8)])
def test_determinism_under_seed(physics, world, steps):
    a = _trajectory(physics, world, 7, steps)
    b = _trajectory(physics, world, 7, steps)
    c = _trajectory(physics, world, 8, steps)
    assert np.array_equal(a, b)  # bit for bit
    assert not np.array_equal(a, c)


def test_reset_replays_the_run():
    with Simulation("arena", "kinematic", seed=5) as sim:
        def run():
            for _ in range(10):
                sim.robot.drive(8, 12, 1.024)
            return (sim.robot.pose, [m.pose for m in sim.movers], sim.robot.read_proximity())
        first = run()
        sim.reset()
        assert sim.time == 0.0 and sim.robot.pose == pytest.approx(sim.world.robot_start)
        second = run()
        assert first[0] == second[0] and first[1] == second[1]
        assert np.array_equal(first[2], second[2])


def test_wrap_and_theta_continuity():
    with Simulation("open", "kinematic", params=QUIET) as sim:
        sim.robot.drive(-20, 20, 3.0)
        th = sim.robot.pose[2]
        assert wrap_angle(th) == pytest.approx(wrap_angle(2 * 20 * 0.008 * 3.0 / 0.053))
