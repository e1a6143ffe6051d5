"""Command fusion of homing and obstacle avoidance (thesis §6.3, SPEC §6).

Every step the homing recommendation of the controller and the Braitenberg avoidance
recommendation of :mod:`khepera.braitenberg` are summed into the command sent to the wheels; the
training sample pairs the observed motion with that fused command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from khepera.braitenberg import DEFAULT_THRESHOLD, DEFAULT_WEIGHTS, avoidance
from khepera.kinematics import round_speed


@dataclass
class Fusion:
    """Sum of homing and avoidance, clamped to [cmin, cmax] and rounded (eq. 17).

    gain scales the avoidance weights (per sensor [left, right] units at full activation);
    readings below ``threshold`` count as free space, where the fused command equals the homing
    command exactly.
    """

    cmin: int = -20
    cmax: int = 20
    gain: float = 1.0
    threshold: float = DEFAULT_THRESHOLD
    weights: np.ndarray = field(default_factory=lambda: DEFAULT_WEIGHTS.copy())

    def __post_init__(self) -> None:
        """One-line ValueError naming the first parameter out of range."""
        for name in ("cmin", "cmax"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise ValueError(f"fusion {name}={v!r} must be an integer speed")
        if self.cmin >= self.cmax:
            raise ValueError(f"fusion cmin={self.cmin!r} must be < cmax={self.cmax!r}")
        for name, lo, hi in (("gain", 0.0, math.inf), ("threshold", 0.0, 1023.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and lo <= v and (v < hi)):
                raise ValueError(f"fusion {name}={v!r} must be a finite number in [{lo}, {hi})")
        w = np.asarray(self.weights)
        if w.shape != (8, 2) or w.dtype.kind not in "iuf" or not np.all(np.isfinite(w)):
            raise ValueError("fusion weights must be an 8 x 2 array of finite numbers")

    def __call__(self, homing: tuple[int, int], proximity) -> tuple[int, int]:
        rec = avoidance(proximity, self.weights, self.gain, self.threshold)
        if not rec.any():
            return int(homing[0]), int(homing[1])
        return (round_speed(float(homing[0]) + float(rec[0]), self.cmin, self.cmax),  # eq. 17
                round_speed(float(homing[1]) + float(rec[1]), self.cmin, self.cmax))
