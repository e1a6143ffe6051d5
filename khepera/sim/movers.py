"""The world's moving Kheperas: constant forward drive plus a Braitenberg reflex (thesis §6.2).

Every ``mover_period`` s (world file; 0.256 s in the arena) all movers read their IR sensors
(one batch of rays, ``MOVER_IR_RAYS`` per sensor: they only avoid things) and set new wheel
speeds; a mover that made no progress for ``ESCAPE_AFTER`` s turns on the spot, in a random
direction, for 0.5-1.5 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..braitenberg import DEFAULT_THRESHOLD, avoidance
from ..kinematics import round_speed
from ..params import RobotParams
from .backend import RobotBody
from .ir import IRSensors

MOVER_IR_RAYS = 1  # rays per sensor of the moving robots: they only avoid things (speed)
ESCAPE_AFTER = 1.0  # s a mover may be stuck before it turns away at random
ESCAPE_SPEED = 6  # units, turn-in-place speed of the escape rule
MOVER_RGBA = (0.85, 0.2, 0.15, 1.0)


def mover_params(learner: RobotParams) -> RobotParams:
    """The movers' parameters: nominal geometry, the learner's noise and IR settings."""
    p = learner
    return RobotParams(
        motor_noise=p.motor_noise, motor_noise_period=p.motor_noise_period,
        ir_noise=p.ir_noise, ir_model=p.ir_model, ir_range=p.ir_range,
        ir_rays=min(p.ir_rays, MOVER_IR_RAYS), ir_cone=p.ir_cone, ambient_dark=p.ambient_dark)


class Mover:
    """A moving obstacle Khepera: constant forward drive plus Braitenberg avoidance on its own
    (noisy) IR readings, re-evaluated every ``period`` s; if it made no progress for
    ``ESCAPE_AFTER`` s it turns on the spot, in a random direction, for 0.5-1.5 s."""

    def __init__(self, body: RobotBody, ir: IRSensors, speed: int, period: float,
                 rng: np.random.Generator):
        self.body = body
        self.ir = ir
        self.speed = int(speed)
        self.period = float(period)
        self.rng = rng
        self._stuck = 0.0
        self._last_xy = body.pose[:2]
        self._escape_until = -1.0
        self._escape_cmd = (0, 0)
        lim = body.params.speed_limit
        self._cruise = round_speed(self.speed, -lim, lim)  # eq. 17, the free-space command

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose (x [m], y [m], theta [rad])."""
        return self.body.pose

    def control(self, proximity: np.ndarray, t: float) -> None:
        """New wheel command from the IR readings ``proximity`` at sim time ``t`` [s]."""
        body = self.body
        if t < self._escape_until - 1e-9:
            return
        x, y, _ = body.pose
        moved = math.hypot(x - self._last_xy[0], y - self._last_xy[1])
        self._last_xy = (x, y)
        if moved < 0.002:  # (a mover sliding along a wall is blocked but makes progress)
            self._stuck += self.period
        else:
            self._stuck = 0.0
        body.blocked = False
        motors = body.motors
        if self._stuck >= ESCAPE_AFTER:
            turn = ESCAPE_SPEED if self.rng.random() < 0.5 else -ESCAPE_SPEED
            self._escape_cmd = (-turn, turn)
            self._escape_until = t + self.rng.uniform(0.5, 1.5)
            self._stuck = 0.0
            motors.command(*self._escape_cmd)
            return
        if max(proximity.tolist()) <= DEFAULT_THRESHOLD:  # free space: no avoidance (+-0.0)
            left = right = self._cruise
        else:
            lim = body.params.speed_limit
            rec = avoidance(proximity)
            left = round_speed(self.speed + float(rec[0]), -lim, lim)  # eq. 17
            right = round_speed(self.speed + float(rec[1]), -lim, lim)
        motors.command(left, right)


class Fleet:
    """The movers of a simulation and the schedule of their reflex: updates at sim times
    0, period, 2 period, ... (a ``khepera.sim.backend.MoverSchedule``)."""

    def __init__(self, movers: list[Mover], period: float,
                 read: Callable[[list[RobotBody], list[IRSensors]], list[np.ndarray]]):
        self.movers = movers
        self.period = period
        self.updates = 0  # reflex updates done
        self._read = read
        self._bodies = [m.body for m in movers]
        self._irs = [m.ir for m in movers]

    def __bool__(self) -> bool:
        return bool(self.movers)

    @property
    def next_update(self) -> float:
        return self.updates * self.period

    def due(self, t: float) -> bool:
        return bool(self.movers) and t >= self.updates * self.period - 1e-9

    def update(self, t: float) -> None:
        readings = self._read(self._bodies, self._irs)
        for m, prox in zip(self.movers, readings, strict=True):
            m.control(prox, t)
        self.updates += 1
