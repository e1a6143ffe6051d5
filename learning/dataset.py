"""Motor-babbling datasets in HDF5 (thesis §4.4, SPEC §5); schema in docs/dataset_schema.md.

A file holds one sample per row under ``/samples/``: ``v`` (n, 2) [m, rad] the observed
displacement, ``c`` (n, 2) [speed units] the command, ``pose_before``/``pose_after`` (n, 3)
[m, m, rad] ground truth (NaN when unknown, e.g. on a real robot), ``ir`` (n, 8) proximity
readings after the step, ``dt`` (n,) [s] the step time. File attributes record what is needed
to reproduce it (robot and noise parameters, t, seed, world, physics, software version).

Crash safety: rows are allocated ahead (the datasets are resized rarely, by doubling, and the
new chunks written with the fill value at once), samples are buffered and written in blocks
into those rows, the file is flushed, and only then the fixed-size ``n_samples`` attribute (the
commit mark) is overwritten in place and flushed again. Nothing touches the file between blocks
and a block changes no metadata but that one attribute, so SIGINT, SIGTERM or SIGKILL leave a
readable file holding every sample of the last flushed block; readers trust ``n_samples`` over
the dataset lengths (a closed file is trimmed to it).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

SCHEMA = "khepera-som/babble"
SCHEMA_VERSION = 1

# name -> (trailing shape, kind); kind "f" float64, "i" int32
COLUMNS: dict[str, tuple[tuple[int, ...], str]] = {
    "v": ((2,), "f"),
    "c": ((2,), "i"),
    "pose_before": ((3,), "f"),
    "pose_after": ((3,), "f"),
    "ir": ((8,), "f"),
    "dt": ((), "f"),
}
# rows allocated ahead at most (about 10 MB); past that the datasets grow by doubling
MAX_AHEAD = 1 << 16
# attributes whose values must agree for --append (unless forced)
MATCH_ATTRS = ("robot", "noise", "t", "physics")
JSON_ATTRS = ("robot", "noise", "segments")
UNITS = {"v": "m, rad", "c": "speed units (1 unit = 1 pulse / 10 ms)",
         "pose_before": "m, m, rad (NaN: unknown)", "pose_after": "m, m, rad (NaN: unknown)",
         "ir": "0..1023 proximity (NaN: not read)", "dt": "s"}


class DatasetError(ValueError):
    """A babbling dataset that cannot be read or appended to; the message is one line and names
    the file and the problem."""


def _encode(value):
    if isinstance(value, dict | list | tuple):
        return json.dumps(value, sort_keys=True)
    if value is None:
        return "null"
    return value


def _decode(name: str, value):
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        value = value.item()
    if name in JSON_ATTRS and isinstance(value, str):
        return json.loads(value)
    return value


def _same(a, b) -> bool:
    if isinstance(a, float | int) and isinstance(b, float | int):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class BabbleWriter:
    """Append babbling samples to an HDF5 file in flushed blocks.

    ``attrs``: file attributes; must hold ``robot`` (RobotParams.to_dict()) and ``t`` [s], should
    hold ``noise``, ``seed``, ``world``, ``physics``, ``cmin``, ``cmax``. Schema name/version,
    software version and creation time are added. ``append``: resume an existing file (a new
    one is created if there is none); its robot, noise, t and physics attributes must equal
    ``attrs`` unless ``force``. Without ``append`` an existing file is refused unless ``force``
    (then it is overwritten). ``block``: samples per flushed block. ``expected``: number of new
    samples expected (rows are allocated ahead in one go, at most MAX_AHEAD; the datasets grow
    by doubling past that and are trimmed to the sample count on close).

    Use as a context manager, or call :meth:`close`; both write what is buffered.
    """

    def __init__(self, path, attrs: dict, append: bool = False, force: bool = False,
                 block: int = 256, expected: int | None = None):
        import h5py

        from khepera import __version__

        self.path = os.fspath(path)
        self.block = int(block)
        if self.block < 1:
            raise ValueError(f"block {block!r} must be >= 1")
        for key in ("robot", "t"):
            if key not in attrs:
                raise ValueError(f"BabbleWriter: attrs must contain {key!r}")
        attrs = dict(attrs)
        attrs.setdefault("software_version", __version__)
        self._buf: dict[str, list] = {k: [] for k in COLUMNS}
        self._f = None
        exists = os.path.exists(self.path)
        if exists and append:
            existing = read_dataset(self.path)  # validates; raises DatasetError
            for key in MATCH_ATTRS:
                if key in attrs and not _same(existing.attrs.get(key), attrs[key]) and not force:
                    raise DatasetError(f"{self.path}: made with other {key} "
                                       f"({_short(existing.attrs.get(key), attrs[key])}); "
                                       "use --force to append anyway")
            try:
                self._f = h5py.File(self.path, "a")
            except OSError as exc:
                raise DatasetError(f"{self.path}: cannot open for appending ({exc})") from None
            self.n_start = int(existing.n)
            segments = existing.attrs.get("segments") or []
        else:
            if exists and not force:
                raise DatasetError(f"{self.path}: file exists; use --append to resume it or "
                                   "--force to overwrite it")
            try:
                self._f = h5py.File(self.path, "w")
            except OSError as exc:
                raise DatasetError(f"{self.path}: cannot create ({exc})") from None
            self._f.attrs["schema"] = SCHEMA
            self._f.attrs["schema_version"] = SCHEMA_VERSION
            grp = self._f.create_group("samples")
            for name, (shape, kind) in COLUMNS.items():
                grp.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape),
                                   dtype="f8" if kind == "f" else "i4",
                                   chunks=(self.block, *shape),
                                   fillvalue=np.nan if kind == "f" else 0)
            for name, units in UNITS.items():
                grp[name].attrs["units"] = units
            self.n_start = 0
            segments = []
        self._n_file = self.n_start
        self._capacity = self._f["samples"]["v"].shape[0]
        segment = {"start": self.n_start, "seed": attrs.get("seed"),
                   "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "software_version": attrs["software_version"]}
        self._segments = [*segments, segment]
        for key, value in attrs.items():
            if key in ("schema", "schema_version", "n_samples", "segments"):
                continue
            if append and exists and key in ("seed", "created", "software_version"):
                continue  # the first segment's values stay; each segment is in "segments"
            self._f.attrs[key] = _encode(value)
        if "created" not in self._f.attrs:
            self._f.attrs["created"] = segment["created"]
        # variable-length attributes are written here and in close() only, never per block
        self._f.attrs["segments"] = _encode(self._segments)
        self._f.attrs["n_samples"] = np.int64(self._n_file)
        self._reserve(self._n_file + max(min(int(expected or 0), MAX_AHEAD), self.block))
        self._f.flush()

    # -- writing ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Samples in the file plus those buffered."""
        return self._n_file + len(self._buf["v"])

    @property
    def n_flushed(self) -> int:
        """Samples safely in the file."""
        return self._n_file

    def _reserve(self, rows: int) -> None:
        """Grow every dataset to at least ``rows`` rows, writing the fill value so that the
        chunks are allocated now: later blocks then only write raw data into place."""
        if rows <= self._capacity:
            return
        grp = self._f["samples"]
        old = self._capacity
        for name, (shape, kind) in COLUMNS.items():
            grp[name].resize(rows, axis=0)
            grp[name][old:rows] = np.full((rows - old, *shape), np.nan if kind == "f" else 0,
                                          dtype=float if kind == "f" else np.int32)
        self._capacity = rows
        self._f.flush()

    def add(self, v, c, pose_before=None, pose_after=None, ir=None, dt=math.nan) -> None:
        """Buffer one sample (v [m, rad], c [units], poses [m, m, rad], ir (8,), dt [s]);
        writes a block when ``block`` samples are buffered."""
        nan3 = (math.nan,) * 3
        row = {"v": np.asarray(v, dtype=float).reshape(2),
               "c": np.asarray(c).reshape(2),
               "pose_before": np.asarray(nan3 if pose_before is None else pose_before,
                                         dtype=float).reshape(3),
               "pose_after": np.asarray(nan3 if pose_after is None else pose_after,
                                        dtype=float).reshape(3),
               "ir": np.asarray((math.nan,) * 8 if ir is None else ir, dtype=float).reshape(8),
               "dt": float(dt)}
        for k, value in row.items():
            self._buf[k].append(value)
        if len(self._buf["v"]) >= self.block:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples, flush, then advance the commit mark ``n_samples`` and
        flush again (the crash-safe point): a reader never counts rows that are not on disk."""
        m = len(self._buf["v"])
        if not m:
            return
        n0 = self._n_file
        if n0 + m > self._capacity:
            self._reserve(max(n0 + m, 2 * self._capacity))
        grp = self._f["samples"]
        for name, (_, kind) in COLUMNS.items():
            grp[name][n0:n0 + m] = np.asarray(self._buf[name],
                                              dtype=float if kind == "f" else np.int32)
            self._buf[name] = []
        self._f.flush()
        self._n_file = n0 + m
        self._f.attrs.modify("n_samples", np.int64(self._n_file))  # in place, fixed size
        self._f.flush()

    def close(self) -> None:
        """Write what is buffered, trim the datasets to the sample count, record the segment
        and close the file."""
        if self._f is None or not self._f.id.valid:
            return
        self.flush()
        for name in COLUMNS:
            self._f["samples"][name].resize(self._n_file, axis=0)
        self._segments[-1]["n"] = self._n_file - self.n_start
        self._f.attrs["segments"] = _encode(self._segments)
        self._f.close()

    def __enter__(self) -> BabbleWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _short(a, b) -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        diff = [k for k in sorted(set(a) | set(b)) if not _same(a.get(k), b.get(k))]
        return ", ".join(f"{k}: file {a.get(k)!r} vs {b.get(k)!r}" for k in diff[:3])
    return f"file {a!r} vs {b!r}"


@dataclass
class Dataset:
    """A babbling dataset read from HDF5: arrays of n rows (see module docstring) and attrs."""

    path: str
    v: np.ndarray
    c: np.ndarray
    pose_before: np.ndarray
    pose_after: np.ndarray
    ir: np.ndarray
    dt: np.ndarray
    attrs: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.v)


def read_dataset(path) -> Dataset:
    """Read and validate a babbling dataset; DatasetError (one line, naming the file and the
    problem) for a missing or non-HDF5 file, wrong schema or version, a missing dataset, wrong
    shapes or dtypes, or NaN/infinite rows in v or c (poses, ir and dt may be NaN: unknown)."""
    import h5py

    path = os.fspath(path)
    if not os.path.exists(path):
        raise DatasetError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file ({str(exc).splitlines()[0]})") \
            from None
    try:
        with f:
            return _read_open(path, f)
    except (OSError, KeyError, RuntimeError) as exc:  # damage found while reading
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{path}: damaged file ({first})") from None


def _read_open(path: str, f) -> Dataset:
    import h5py

    schema = _decode("schema", f.attrs.get("schema"))
    if schema != SCHEMA:
        raise DatasetError(f"{path}: not a babbling dataset (schema {schema!r}, expected "
                           f"{SCHEMA!r})")
    version = _decode("schema_version", f.attrs.get("schema_version"))
    if not isinstance(version, int) or not (1 <= version <= SCHEMA_VERSION):
        raise DatasetError(f"{path}: schema version {version!r} is not supported (this "
                           f"software reads 1..{SCHEMA_VERSION})")
    try:
        attrs = {k: _decode(k, f.attrs[k]) for k in f.attrs}
    except (ValueError, TypeError) as exc:
        raise DatasetError(f"{path}: unreadable attribute ({exc})") from None
    if "samples" not in f or not isinstance(f["samples"], h5py.Group):
        raise DatasetError(f"{path}: missing group /samples")
    grp = f["samples"]
    lengths = {}
    for name, (shape, kind) in COLUMNS.items():
        if name not in grp or not isinstance(grp[name], h5py.Dataset):
            raise DatasetError(f"{path}: missing dataset /samples/{name}")
        ds = grp[name]
        if ds.ndim != 1 + len(shape) or tuple(ds.shape[1:]) != shape:
            want = "(n" + "".join(f", {s}" for s in shape) + ")"
            raise DatasetError(f"{path}: /samples/{name} has shape {ds.shape}, expected "
                               f"{want}")
        ok = ds.dtype.kind == "f" if kind == "f" else ds.dtype.kind in "iu"
        if not ok:
            raise DatasetError(f"{path}: /samples/{name} has dtype {ds.dtype}, expected "
                               f"{'float' if kind == 'f' else 'integer'}")
        lengths[name] = ds.shape[0]
    n = attrs.get("n_samples", min(lengths.values()))
    if not isinstance(n, int) or n < 0:
        raise DatasetError(f"{path}: attribute n_samples {n!r} is not a count")
    short = {k: m for k, m in lengths.items() if m < n}
    if short:
        name, m = next(iter(short.items()))
        raise DatasetError(f"{path}: /samples/{name} has {m} rows, n_samples says {n}")
    arrays = {name: grp[name][:n] for name in COLUMNS}
    for name in ("v", "c"):
        a = arrays[name].reshape(n, -1)
        bad = ~np.isfinite(a.astype(float)).all(axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            listed = ", ".join(str(r) for r in rows[:5]) + (", ..." if len(rows) > 5 else "")
            raise DatasetError(f"{path}: /samples/{name} has NaN or infinite values in "
                               f"{len(rows)} row(s): {listed}")
    attrs["n_samples"] = n
    return Dataset(path=path, attrs=attrs, **{k: arrays[k] for k in COLUMNS})


def dataset_attrs(robot_params, t: float, seed: int | None, world: str, physics: str,
                  cmin: int, cmax: int, **extra) -> dict:
    """The standard attribute dict for :class:`BabbleWriter` from a RobotParams."""
    rp = robot_params.to_dict()
    noise = {"motor_noise": rp["motor_noise"], "motor_noise_period": rp["motor_noise_period"],
             "ir_noise": rp["ir_noise"]}
    return {"robot": rp, "noise": noise, "t": float(t), "seed": seed, "world": str(world),
            "physics": str(physics), "cmin": int(cmin), "cmax": int(cmax), **extra}
