"""The one robot interface that everything above ``khepera/`` uses.

A :class:`Robot` is what the Khepera's SerCom protocol offers (SPEC §2): set wheel speeds,
read 8 proximity and 8 ambient values, read and reset the two encoder counters. ``advance``
lets time pass: the simulator steps its world, a real robot waits on the wall clock.

A :class:`SensorySystem` is the thesis' "sensory system" (§4.2): it tells the controller where a
target is (u = [d, a]) and how the robot moved during the last step (v). The simulator answers
from ground truth; the hardware answers from encoder odometry.

A :class:`GroundTruth` is what only a simulator knows (the true pose, teleporting, contacts).
Code above ``khepera/`` takes it as an optional extra, so the same loop
(:mod:`learning.loop`) runs on the simulated robot and on a Khepera over SerCom.
"""

from __future__ import annotations

import abc
import math
from numbers import Integral, Real
from typing import Protocol, runtime_checkable

import numpy as np

from .params import RobotParams


def check_speed(value, limit: int, name: str = "speed") -> int:
    """Return ``value`` as an int if it is an integral number with |value| <= limit.

    Raises ValueError naming the value otherwise (NaN, infinity, a fraction, out of range,
    a bool or a non-number).
    """
    if type(value) is int:  # the common case, without the number-ABC checks
        ivalue = value
    elif isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} {value!r} is not an integer speed")
    elif isinstance(value, Integral):
        ivalue = int(value)
    else:
        f = float(value)
        if not math.isfinite(f) or f != math.floor(f):
            raise ValueError(f"{name} {value!r} is not an integer speed")
        ivalue = int(f)
    if abs(ivalue) > limit:
        raise ValueError(f"{name} {value!r} is out of range [-{limit}, {limit}]")
    return ivalue


class Robot(abc.ABC):
    """A Khepera, simulated or real. Speeds are integer speed units (1 unit = 8 mm/s nominal)."""

    params: RobotParams

    # -- motors -------------------------------------------------------------------------
    @abc.abstractmethod
    def set_speeds(self, left: int, right: int) -> None:
        """Command wheel speeds [units]; ValueError for non-integer, NaN or |speed| > limit."""

    def stop(self) -> None:
        """Command zero speed on both wheels."""
        self.set_speeds(0, 0)

    # -- time ---------------------------------------------------------------------------
    @abc.abstractmethod
    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of robot time pass with the current speeds."""

    @property
    @abc.abstractmethod
    def time(self) -> float:
        """Robot time [s] since creation (simulated or wall clock)."""

    def drive(self, left: int, right: int, seconds: float) -> None:
        """Command speeds, let ``seconds`` pass. One control step of the thesis."""
        self.set_speeds(left, right)
        self.advance(seconds)

    # -- sensors ------------------------------------------------------------------------
    @abc.abstractmethod
    def read_proximity(self) -> np.ndarray:
        """The 8 IR proximity values, int array (8,), 0 (nothing) .. 1023 (contact)."""

    @abc.abstractmethod
    def read_ambient(self) -> np.ndarray:
        """The 8 ambient light values, int array (8,), ~500 in the dark, lower under light."""

    @abc.abstractmethod
    def read_encoders(self) -> tuple[int, int]:
        """The left and right position counters [pulses]."""

    @abc.abstractmethod
    def reset_encoders(self, left: int = 0, right: int = 0) -> None:
        """Set the position counters [pulses]."""

    # -- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        """Release the robot (a real robot is stopped first). Nothing to do by default."""
        return None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SensorySystem(abc.ABC):
    """Target and displacement observations for the controller (thesis §4.2, SPEC §3-4)."""

    @abc.abstractmethod
    def target_vector(self, target_xy) -> np.ndarray:
        """u = [d [m], a [rad]] of a world target, a wrapped to (-pi, pi]."""

    @abc.abstractmethod
    def begin_step(self) -> None:
        """Remember the robot's pose at the start of a control step."""

    @abc.abstractmethod
    def displacement(self) -> np.ndarray:
        """v = [chord length [m], chord angle [rad]] since the last ``begin_step``, in the frame
        the robot had then."""


@runtime_checkable
class GroundTruth(Protocol):
    """What only a simulator knows about its robot (``khepera.sim.SimRobot`` has all four)."""

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose (x [m], y [m], theta [rad]) in the world frame."""

    def place(self, x: float, y: float, theta: float) -> None:
        """Teleport the robot to a pose [m, m, rad] (encoders untouched)."""

    @property
    def in_contact(self) -> bool:
        """True while the robot touches a wall, an obstacle or another robot."""

    @property
    def blocked(self) -> bool:
        """True if the last step was cut short or deflected by a contact."""
