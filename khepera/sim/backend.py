"""What a motion backend is: the ``Physics`` enum, the ``MotionBackend`` and ``RobotBody``
protocols, and the wheel motors every backend drives (``Motors``).

A backend moves the robots of one :class:`~khepera.sim.Simulation` in one PyBullet client:
it builds the world's bodies, ``spawn`` s a :class:`RobotBody` per robot (``command``, ``pose``,
``place``, ``encoders``, ``in_contact``), ``advance`` s them all in simulated time and casts IR
rays for the IR pipeline (``khepera.sim.ir``). ``khepera.sim.simulation.BACKENDS`` maps each
``Physics`` member to its backend class; a new backend is one module with one such class.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from typing import ClassVar, Protocol

import numpy as np

from ..params import RobotParams
from ..sensors import RayLayout
from ..world import World

CONTACT_EPS = 5e-4  # m, ``in_contact`` when closer than this
NOISE_BLOCK = 64  # noise draws taken from a random stream at once (the same numbers, faster)


class Physics(enum.StrEnum):
    """Which motion model moves the robots."""

    KINEMATIC = "kinematic"
    DYNAMIC = "dynamic"

    @classmethod
    def parse(cls, value) -> Physics:
        """A Physics from an enum member or its name ("kinematic", "dynamic")."""
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise ValueError(f"physics {value!r} must be one of {names}") from None


def quat(theta: float) -> tuple[float, float, float, float]:
    """PyBullet quaternion of a rotation by ``theta`` [rad] about the vertical axis."""
    return (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))


class Motors:
    """The two wheel motors of one robot (SPEC §1): the commanded speeds [units], their noise
    and the executed speeds.

    Each wheel's executed speed is the command times its gain times (1 + motor_noise u),
    u ~ U[-1, 1] drawn from ``rng`` per command (and, with ``motor_noise_period = "tick"``,
    again by the backend at every 10 ms tick).
    """

    def __init__(self, params: RobotParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.units = (0, 0)  # commanded speeds [units]
        self.factors = (1.0, 1.0)  # noise factors (1 + motor_noise u)
        self.v = (0.0, 0.0)  # executed wheel surface speeds [m/s]
        self.exec_units = (0.0, 0.0)  # executed speeds [units = pulses per tick]
        self.k = params.wheel_speed_per_unit  # m/s per unit
        self.tick_noise = params.motor_noise_period == "tick"
        self._u: list[float] = []  # noise draws not used yet (see draw_noise)

    def command(self, left: int, right: int) -> None:
        """New wheel command [units] (already validated); draws the motor noise."""
        self.units = (left, right)
        self.draw_noise()

    def draw_noise(self) -> None:
        """Redraw the noise factors and recompute the executed speeds."""
        p = self.params
        if not self._u:
            # 2 per draw, NOISE_BLOCK draws at a time: the same numbers as one call per draw
            self._u = self.rng.uniform(-1.0, 1.0, 2 * NOISE_BLOCK).tolist()[::-1]
        u = self._u
        u0, u1 = u.pop(), u.pop()
        self.factors = (1.0 + p.motor_noise * u0, 1.0 + p.motor_noise * u1)
        el = self.units[0] * p.wheel_gain_left * self.factors[0]
        er = self.units[1] * p.wheel_gain_right * self.factors[1]
        self.exec_units = (el, er)
        self.v = (el * self.k, er * self.k)


class RobotBody(Protocol):
    """One simulated Khepera's body in a backend: motors, pose, encoders, contacts."""

    params: RobotParams
    motors: Motors
    blocked: bool  # the last advance was cut short or deflected by a contact

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose (x [m], y [m], theta [rad])."""

    def command(self, left: int, right: int) -> None:
        """New wheel command [units] (already validated)."""

    def place(self, x: float, y: float, theta: float) -> None:
        """Teleport (clears the contact state; encoders untouched)."""

    def encoders(self) -> tuple[float, float]:
        """Pulses counted by the two encoders (floats; the robot reports them rounded)."""

    def reset_encoders(self, left: int, right: int) -> None:
        """Set the two encoder counters [pulses]."""

    def in_contact(self) -> bool:
        """True if the body is within ``CONTACT_EPS`` of a wall, an obstacle or a robot."""


class MoverSchedule(Protocol):
    """What a backend's ``advance`` needs of the moving robots (``khepera.sim.movers.Fleet``):
    their reflex is updated at sim times 0, period, 2 period, ..."""

    def __bool__(self) -> bool:
        """True if there are movers."""

    @property
    def next_update(self) -> float:
        """Sim time [s] of the next reflex update."""

    def due(self, t: float) -> bool:
        """True if the reflex update is due at sim time ``t`` [s]."""

    def update(self, t: float) -> None:
        """Read the movers' IR sensors and update their wheel commands at time ``t`` [s]."""


class MotionBackend(Protocol):
    """How the robots of one simulation move (see the module docstring)."""

    floor_collision: ClassVar[bool]  # does the floor take part in collisions?

    def __init__(self, cid: int, world: World, urdf_dir: str) -> None:
        """Set up PyBullet client ``cid`` and build ``world``'s static bodies in it."""

    @property
    def time(self) -> float:
        """Simulated time [s]."""

    def spawn(self, params: RobotParams, start, motor_rng: np.random.Generator,
              rgba) -> RobotBody:
        """A new robot at ``start`` (x, y, theta) with motor noise from ``motor_rng``."""

    def advance(self, seconds: float, movers: MoverSchedule) -> None:
        """Step every robot by ``seconds`` of simulated time, updating the movers' reflex
        when it is due."""

    def cast_rays(self, owners: list[tuple[RobotBody, RayLayout]],
                  rays: Callable[[], tuple[np.ndarray, np.ndarray]]
                  ) -> Sequence[float] | None:
        """Hit fractions (n floats, a list or an array) of the IR rays of ``owners`` = (body,
        its ray layout), 1.0 where a ray hits nothing; None if no ray hits anything.
        ``rays()`` gives the rays' starts and ends (n, 3) [m] in owner order (a backend that
        can tell that no ray may hit anything need not call it). A ray never sees its own
        robot."""

    def sync_scene(self) -> None:
        """Put every PyBullet body where its robot is (before the scene is rendered)."""

