"""The SOM lattice and the winner rule of the extended SOM (thesis §4.2, SPEC §3).

Neuron r has lattice coordinates (i, j), i = 0..X-1 indexing distance (rows of the ordered
initialisation) and j = 0..Y-1 indexing angle; neurons are stored flat, index r = i * Y + j.
"""

from __future__ import annotations

import numpy as np

from khepera.kinematics import wrap_angle

_TWO_PI = 2 * np.pi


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
        self._half_neg_d2 = -0.5 * self.dist2

    def h(self, s, sigma: float | None) -> np.ndarray:
        """Neighbourhood h(r, s) = exp(-|r - s|^2 / (2 sigma^2)) (eq. 14) for all r.

        ``s`` an int gives shape (N,); an int array of winners gives (len(s), N).
        ``sigma`` None or 0 gives the single-neuron update (eq. 26): 1 at s, 0 elsewhere.
        """
        if not sigma:
            return (self.dist2[s] == 0).astype(float)
        return np.exp(self._half_neg_d2[s] * (1.0 / (sigma * sigma)))  # eq. 14

    def h_factors(self, sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 14 as its two per-axis factors: h(r, s) = hx[i_r, i_s] hy[j_r, j_s], hx (X, X),
        hy (Y, Y). The kernel is separable on the lattice, so H @ Z costs O(N (X + Y)) as two
        small products (:func:`learning.batch.apply_kernel`). ``sigma`` > 0."""
        two_s2 = 2.0 * sigma * sigma
        hx = np.exp(-np.subtract.outer(np.arange(self.X), np.arange(self.X)) ** 2 / two_s2)
        hy = np.exp(-np.subtract.outer(np.arange(self.Y), np.arange(self.Y)) ** 2 / two_s2)
        return hx, hy

    def neighbourhood_matrix(self, sigma: float | None) -> np.ndarray:
        """h(r, s) for every pair, (N, N), symmetric."""
        return self.h(np.arange(self.n), sigma)


def ordered_grid(X: int, Y: int, d_max: float, a_min: float, a_max: float) -> np.ndarray:
    """The ordered initialisation (eqs. 19-23) on the regular grid of the online SOM: corners
    [0, a_min], [0, a_max], [d_max, a_min], [d_max, a_max], so eqs. 19-23 reduce to
    d_r = i d_max / (X - 1) and a_r = a_min + j (a_max - a_min) / (Y - 1). Flat (X*Y, 2)."""
    fi = np.arange(X) / (X - 1) if X > 1 else np.zeros(1)
    fj = np.arange(Y) / (Y - 1) if Y > 1 else np.zeros(1)
    d = np.repeat(fi * d_max, Y)  # eqs. 21-22 along i
    a = np.tile(a_min + fj * (a_max - a_min), X)  # eqs. 19-20, 23 along j
    return np.stack([d, a], axis=1)


def bilinear_grid(X: int, Y: int, w11, w1Y, wX1, wXY) -> np.ndarray:
    """w for an X x Y lattice from its four corners by eqs. 19-23 (edges by linear
    interpolation, eqs. 19-22; interior between the side edges, eq. 23), flat (N, 2)."""
    p = (np.arange(X) / (X - 1) if X > 1 else np.zeros(1))[:, None, None]
    q = (np.arange(Y) / (Y - 1) if Y > 1 else np.zeros(1))[None, :, None]
    w11, w1Y, wX1, wXY = (np.asarray(c, dtype=float) for c in (w11, w1Y, wX1, wXY))
    grid = (1 - p) * (1 - q) * w11 + (1 - p) * q * w1Y + p * (1 - q) * wX1 + p * q * wXY
    return grid.reshape(X * Y, 2)


def winner(w: np.ndarray, u, K: int, b: float, g: float) -> int:
    """Winner s for input u = [d, a] (eqs. 9-11).

    Take the K neurons whose angle a_r is nearest to a (wrapped across +-pi; ties at the K-th
    place to the lower index), then among them the smallest Q^2 = b (d_r - d)^2 +
    g (a_r - a)^2 (ties to the lower index). One input; :func:`winners` is the same rule for
    many inputs at once.
    """
    da = w[:, 1] - float(u[1])
    da += np.pi
    np.mod(da, _TWO_PI, out=da)
    da -= np.pi
    np.abs(da, out=da)  # |a_r - a| wrapped
    q2 = w[:, 0] - float(u[0])
    q2 *= q2
    if b != 1.0:
        q2 *= b
    ga = da * da
    ga *= g
    q2 += ga  # eq. 11 (squared): b (d_r - d)^2 + g (a_r - a)^2
    if K >= len(w):  # every neuron is a candidate (eq. 9 selects all): no selection needed
        return int(q2.argmin())
    part = da.copy()
    part.partition(K - 1)
    thr = part[K - 1]  # eq. 9: the K-th smallest angle difference
    mask = da <= thr
    if np.count_nonzero(mask) > K:  # ties at the threshold: keep the lowest indices
        cand = np.flatnonzero(mask)
        less = da[cand] < thr
        mask[cand[~less][K - np.count_nonzero(less):]] = False
    q2[~mask] = np.inf
    return int(q2.argmin())  # eq. 10


def winners(w: np.ndarray, U: np.ndarray, K: int, b: float, g: float) -> np.ndarray:
    """Winners (int array (n,)) for many inputs U (n x 2) at once; the same rule as ``winner``."""
    U = np.asarray(U, dtype=float).reshape(-1, 2)
    da = np.abs(wrap_angle(w[None, :, 1] - U[:, 1, None]))  # (n, N)
    if K >= w.shape[0]:  # all neurons are candidates
        return np.argmin(b * (w[None, :, 0] - U[:, 0, None]) ** 2 + g * da ** 2, axis=1)
    cand = np.sort(np.argsort(da, axis=1, kind="stable")[:, :K], axis=1)  # (n, K)
    rows = np.arange(len(U))[:, None]
    q2 = b * (w[cand, 0] - U[:, 0, None]) ** 2 + g * da[rows, cand] ** 2
    return cand[np.arange(len(U)), np.argmin(q2, axis=1)]


def fast_winners(w: np.ndarray, V: np.ndarray, K: int, b: float, g: float) -> np.ndarray:
    """The winners of :func:`learning.lattice.winners` (eqs. 9-11) without comparing every
    sample with every neuron.

    The neurons are sorted by angle around the circle. Going left and right from a sample's
    angle, the angle differences grow, so its K nearest neurons in angle (eq. 9) are the first
    p on the left and the first K - p on the right, p found by merging the two sorted sides
    (a two-pointer count): a contiguous run of K neurons in the sorted order. Q (eqs. 10-11)
    is then evaluated on that run only. Rows where the K-th place is a tie in angle (the
    lower indices must win, e.g. a column of equal angles) are handed to ``winners``; ties in Q
    go to the lower index. The answer equals ``winners`` except, at most, in ties that only
    rounding decides. Falls back to ``winners`` when 2K + 2 >= N.
    """
    w = np.asarray(w, dtype=float)
    V = np.asarray(V, dtype=float).reshape(-1, 2)
    N = len(w)
    K = int(min(K, N))
    if 2 * K + 2 >= N or len(V) == 0:
        return winners(w, V, K, b, g)
    aw = wrap_angle(w[:, 1])
    order = np.argsort(aw, kind="stable")
    a_sorted = aw[order]
    # the sorted circle unrolled with P = K + 1 neurons of padding each side, shifted by -+2 pi:
    # every window of consecutive entries is then a row of a strided view (no index arrays)
    P = K + 1
    idx = np.concatenate([order[-P:], order, order[:P]])
    a_ext = np.concatenate([a_sorted[-P:] - 2 * np.pi, a_sorted, a_sorted[:P] + 2 * np.pi])
    swv = np.lib.stride_tricks.sliding_window_view
    av = wrap_angle(V[:, 1])
    ins = np.searchsorted(a_sorted, av)  # a_sorted[ins - 1] < av <= a_sorted[ins]
    base = ins + P  # a_ext[base + j]: the (j+1)-th neuron to the right, a_ext[base - 1 - j]
    # the (j+1)-th to the left; their angle differences grow with j on both sides

    def left(j):
        return np.abs(a_ext[base - 1 - j] - av)

    def right(j):
        return np.abs(a_ext[base + j] - av)

    # p (taken from the left) = #{j < K: left(j) < right(K - 1 - j)}: the test is true for
    # j < p and false from p on (left grows, right(K - 1 - j) shrinks), so a binary search
    lo = np.zeros(len(V), dtype=np.intp)
    hi = np.full(len(V), K, dtype=np.intp)
    for _ in range(K.bit_length()):  # K + 1 possible answers
        mid = np.minimum((lo + hi) >> 1, K - 1)
        active = lo < hi
        true = left(mid) < right(K - 1 - mid)
        lo = np.where(active & true, mid + 1, lo)
        hi = np.where(active & ~true, mid, hi)
    p = lo
    rows = np.arange(len(V))
    inf = np.full(len(V), np.inf)
    thr = np.maximum(np.where(p > 0, left(np.maximum(p - 1, 0)), -inf),
                     np.where(p < K, right(np.maximum(K - p - 1, 0)), -inf))
    nxt = np.minimum(left(p), right(K - p))  # the best neurons left out
    tie = nxt <= thr
    start = ins + P - p  # the K-run in a_ext coordinates
    dda = swv(a_ext, K)[start]
    dda -= av[:, None]
    dd = swv(w[idx, 0], K)[start]
    dd -= V[:, 0, None]
    q2 = dd if b == 1.0 else b * dd  # q2 = b dd dd + g dda dda, as ((b dd) dd) + ((g dda) dda)
    q2 *= dd
    dda2 = dda * g
    dda2 *= dda
    q2 += dda2
    j = q2.argmin(axis=1)
    best = q2[rows, j]
    s = idx[start + j]
    eq = q2 == best[:, None]
    if np.count_nonzero(eq) > len(V):  # ties in Q somewhere: the lowest index wins
        multi = np.count_nonzero(eq, axis=1) > 1
        s[multi] = np.min(np.where(eq[multi], swv(idx, K)[start[multi]], N), axis=1)
    if tie.any():
        s[tie] = winners(w, V[tie], K, b, g)
    return s
