"""Online adaptation rules of the extended SOM (thesis §4.3, SPEC §4).

For a training sample (v, c) with winner s:

    w_r += eta   h_sigma(r, s)  (v - w_r)                      # eq. 24
    M_r += eta'  h_sigma'(r, s) dM'_r                          # eq. 27
    dM'_r = rho (c - M_r v) v^T                                # eq. 29, rule "lms" (faithful)

``h`` is the Gaussian of eq. 14 on the lattice, or the indicator of s (eq. 26, "single neuron"):
pass ``h=None`` for that; the update then touches row s only. Both functions update in place.

Remedies for the bad conditioning of eq. 29 on raw [m, rad] inputs (d ~ 0.01-0.16 m against
a ~ 1 rad, so the distance column of M learns ~100 times slower than the angle column):

- "scaled": LMS on scaled inputs v' = S^-1 v, S = diag(d_scale, 1). M is kept in raw units
  (M' = M S), so the output M u needs no change; in raw units the rule reads
  dM' = rho (c - M v) (P v)^T with P = S^-2 = diag(1/d_scale^2, 1).
- "nlms": normalised LMS on the same scaled inputs,
  dM' = rho (c - M v) (P v)^T / (eps + v^T P v): every step removes the fraction
  rho * eta' * h' of the error along the sample's (scaled) direction, whatever its size.
"""

from __future__ import annotations

import numpy as np

M_RULES = ("lms", "scaled", "nlms")


def update_w(w: np.ndarray, s: int, v: np.ndarray, eta: float, h: np.ndarray | None) -> None:
    """Eq. 24 in place on ``w`` (N, 2). The angle difference is not wrapped: every w_r stays a
    convex combination of values in [-pi, pi], so the map keeps its order along a."""
    if h is None:  # eq. 26
        w[s] += eta * (v - w[s])
    else:
        w += (eta * h)[:, None] * (v - w)


def m_preconditioner(rule: str, d_scale: float) -> np.ndarray:
    """Diagonal P of the M rule: ones for "lms", (1/d_scale^2, 1) for "scaled" and "nlms"."""
    if rule == "lms":
        return np.ones(2)
    if rule in ("scaled", "nlms"):
        return np.array([1.0 / (d_scale * d_scale), 1.0])
    raise ValueError(f"m_rule {rule!r} must be one of {', '.join(M_RULES)}")


def update_M(M: np.ndarray, s: int, v: np.ndarray, c: np.ndarray, gain: float,
             h: np.ndarray | None, P: np.ndarray, normalise: bool = False,
             eps: float = 1e-6) -> None:
    """Eqs. 27 and 29 in place on ``M`` (N, 2, 2); ``gain`` = eta'(t) * rho.

    ``P`` is the diagonal preconditioner (:func:`m_preconditioner`), ``normalise`` divides by
    eps + v^T P v (rule "nlms").
    """
    pv = P * v
    if normalise:
        gain = gain / (eps + float(v @ pv))
    if h is None:  # eq. 26
        e = c - M[s] @ v  # (2,)
        M[s] += gain * np.outer(e, pv)
    else:
        if not M.flags.c_contiguous:  # the in-place update below works on a reshaped view
            raise ValueError("update_M needs a C-contiguous M (N, 2, 2) array")
        n = len(M)
        M2 = M.reshape(2 * n, 2)  # rows: (r, output component)
        e = (c - (M2 @ v).reshape(n, 2)) * (gain * h)[:, None]  # h' eta' rho (c - M_r v)
        M2 += np.outer(e.reshape(2 * n), pv)  # ... (P v)^T
