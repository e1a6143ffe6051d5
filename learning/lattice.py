"""The SOM lattice and the winner rule of the extended SOM (thesis §4.2, SPEC §3).

Neuron r has lattice coordinates (i, j), i = 0..X-1 indexing distance (rows of the ordered
initialisation) and j = 0..Y-1 indexing angle; neurons are stored flat, index r = i * Y + j.
"""

from __future__ import annotations

import numpy as np

from khepera.kinematics import wrap_angle


class Lattice:
    """An X x Y lattice: coordinates, squared lattice distances and Gaussian neighbourhoods."""

    def __init__(self, X: int, Y: int):
        if X < 1 or Y < 1:
            raise ValueError(f"lattice {X}x{Y}: both sides must be >= 1")
        self.X, self.Y = int(X), int(Y)
        self.n = self.X * self.Y
        i, j = np.meshgrid(np.arange(self.X), np.arange(self.Y), indexing="ij")
        self.coords = np.stack([i.ravel(), j.ravel()], axis=1).astype(float)  # (N, 2)
        diff = self.coords[:, None, :] - self.coords[None, :, :]
        self.offsets = diff  # (N, N, 2): r - s at [r, s]
        self.dist2 = np.einsum("rsk,rsk->rs", diff, diff)  # (N, N) squared lattice distances

    def h(self, s, sigma: float | None) -> np.ndarray:
        """Neighbourhood h(r, s) = exp(-|r - s|^2 / (2 sigma^2)) (eq. 14) for all r.

        ``s`` an int gives shape (N,); an int array of winners gives (len(s), N).
        ``sigma`` None or 0 gives the single-neuron update (eq. 26): 1 at s, 0 elsewhere.
        """
        d2 = self.dist2[s]
        if not sigma:
            return (d2 == 0).astype(float)
        return np.exp(-d2 / (2.0 * sigma * sigma))

    def neighbourhood_matrix(self, sigma: float | None) -> np.ndarray:
        """h(r, s) for every pair, (N, N), symmetric."""
        return self.h(np.arange(self.n), sigma)


def winner(w: np.ndarray, u, K: int, b: float, g: float) -> int:
    """Winner s for input u = [d, a] (eqs. 9-11).

    Take the K neurons whose angle a_r is nearest to a (wrapped across +-pi; ties to the lower
    index), then among them the smallest Q^2 = b (d_r - d)^2 + g (a_r - a)^2 (ties to the
    lower index).
    """
    da = np.abs(wrap_angle(w[:, 1] - u[1]))
    cand = np.sort(np.argsort(da, kind="stable")[:K])
    q2 = b * (w[cand, 0] - u[0]) ** 2 + g * da[cand] ** 2
    return int(cand[np.argmin(q2)])


def winners(w: np.ndarray, U: np.ndarray, K: int, b: float, g: float) -> np.ndarray:
    """Winners (int array (n,)) for many inputs U (n x 2) at once; the same rule as ``winner``."""
    U = np.asarray(U, dtype=float).reshape(-1, 2)
    da = np.abs(wrap_angle(w[None, :, 1] - U[:, 1, None]))  # (n, N)
    cand = np.sort(np.argsort(da, axis=1, kind="stable")[:, :K], axis=1)  # (n, K)
    rows = np.arange(len(U))[:, None]
    q2 = b * (w[cand, 0] - U[:, 0, None]) ** 2 + g * da[rows, cand] ** 2
    return cand[np.arange(len(U)), np.argmin(q2, axis=1)]
