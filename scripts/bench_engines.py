#!/usr/bin/env python3
"""Ray against the process pool: the same runs on both engines, side by side in one invocation.

    python scripts/bench_engines.py --case 5.3 --runs 2 --steps 100000 --repeats 2 [--json]

Each repeat runs ``--runs`` runs of ``--case`` (``--jobs`` at a time, default 2) on the process
pool, on a Ray started for the call ("ray", as ``reproduce.py --engine ray`` does: its start
and shutdown included) and on a Ray already running ("ray-warm", as on a cluster), in ABBA
order over the repeats so that a drifting machine load falls on all of them alike. Prints the
wall time of each, the time inside the runs (results' wall_time_s), the overhead per run
against the pool, the time outside the runs (wall time minus the runs' own time spread over the
jobs: start, scheduling, results, shutdown; less sensitive to a drifting load than the wall time),
the CPU time (user + system) of the workers, of the engine's other processes (Ray's daemons)
and of this process (:class:`CpuMeter`; still less sensitive to the load) and whether every
engine wrote the same results.json (without wall times). ``--ray-config KEY=VALUE`` runs the
Ray trials with another Ray setting (e.g. ``worker_niceness=15``, Ray's own default).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from fingerprint import _strip  # results.json without wall times (scripts/ is on the path)

from khepera import __version__
from khepera.params import RobotParams
from learning.engines import LOCAL_RAY_CONFIG, start_ray
from learning.presets import CASES
from learning.runs import run_case

_TICK = os.sysconf("SC_CLK_TCK")
_RAY_AGENTS = ("ray::DashboardA", "ray::RuntimeEnv")  # comm names, truncated to 15 characters


def _proc(pid: int) -> tuple[str, int, float, int] | None:
    """(comm, parent pid, user+system CPU [s], start [clock ticks after boot]) of a process,
    None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            stat = f.read()
    except OSError:
        return None
    comm = stat[stat.index("(") + 1:stat.rindex(")")]
    rest = stat[stat.rindex(")") + 2:].split()
    return comm, int(rest[1]), (int(rest[11]) + int(rest[12])) / _TICK, int(rest[19])


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


class CpuMeter:
    """CPU time (user + system) of this process and of every process below it, sampled from
    /proc every ``every`` seconds while inside ``with``, split into the workers that run the
    runs (the pool's workers; Ray's worker processes, idle or not) and the engine's other
    processes (Ray's GCS, raylet, agents, monitors, the progress actor; the pool's fork server
    and resource tracker). A process started inside counts from its start; the CPU a process
    spends in its last ``every`` seconds before it exits is not seen. A sample costs about 2 ms
of CPU of this process (counted in its "driver" CPU)."""

    def __init__(self, every: float = 0.5) -> None:
        self.every = every
        self.first: dict[tuple[int, int], float] = {}
        self.last: dict[tuple[int, int], tuple[str, int, float, str]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> CpuMeter:
        with open("/proc/uptime") as f:
            self._t0_ticks = float(f.read().split()[0]) * _TICK
        self._times0 = os.times()
        self._sample()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()
        t = os.times()
        self.driver_s = (t.user - self._times0.user) + (t.system - self._times0.system)

    def _loop(self) -> None:
        while not self._stop.wait(self.every):
            self._sample()

    def _sample(self) -> None:
        parents: dict[int, list[int]] = {}
        infos = {}
        for name in os.listdir("/proc"):
            if name.isdigit() and (info := _proc(int(name))) is not None:
                infos[int(name)] = info
                parents.setdefault(info[1], []).append(int(name))
        todo, me = list(parents.get(os.getpid(), [])), os.getpid()
        while todo:
            pid = todo.pop()
            todo.extend(parents.get(pid, []))
            comm, ppid, cpu, start = infos[pid]
            key = (pid, start)
            if key not in self.first:  # born inside: count from its start
                self.first[key] = cpu if start < self._t0_ticks else 0.0
                cmd = _cmdline(pid)
            else:
                cmd = self.last[key][3]
            self.last[key] = (comm, ppid if ppid != me else 0, cpu, cmd)

    def split(self) -> dict[str, float]:
        """{"workers_cpu_s", "engine_other_cpu_s", "driver_cpu_s"} over the time inside."""
        servers = {pid for (pid, _), (_, ppid, _, cmd) in self.last.items()
                   if ppid == 0 and "forkserver import main" in cmd}  # its workers: the same
        workers = other = 0.0
        for key, (comm, ppid, cpu, cmd) in self.last.items():
            used = cpu - self.first[key]
            ray_worker = comm.startswith("ray::") and not comm.startswith(_RAY_AGENTS) \
                and comm != "ray::Counter"
            pool_worker = (ppid in servers and key[0] not in servers) or (
                ppid == 0 and comm not in ("gcs_server", "raylet") and "ray/" not in cmd
                and "multiprocessing" not in cmd)
            if ray_worker or pool_worker:
                workers += used
            else:
                other += used
        return {"workers_cpu_s": workers, "engine_other_cpu_s": other,
                "driver_cpu_s": self.driver_s}


def one(engine: str, args, tmp: Path, k: int) -> dict:
    case = CASES[args.case]
    out = tmp / f"{engine}_{k}"
    t0 = time.perf_counter()
    with CpuMeter() as meter:
        res = run_case(case, args.runs, args.steps, args.eval_every, 0, "kinematic",
                       RobotParams(), out, jobs=args.jobs, progress_bar=False,
                       engine="process" if engine == "process" else "ray", resume=False)
    wall = time.perf_counter() - t0
    if res.get("interrupted"):  # run_case returns what was measured; the benchmark stops
        raise KeyboardInterrupt
    digest = hashlib.sha256(json.dumps(_strip(res), sort_keys=True).encode()).hexdigest()[:16]
    cpu = meter.split()
    return {"engine": engine, "repeat": k, "wall_s": wall,
            "in_runs_s": float(sum(r["wall_time_s"] for r in res["runs"])), "results": digest,
            **cpu, "cpu_s": sum(cpu.values()), "load_avg_1min": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        _check(args)
        import ray
    except ImportError:
        print('error: needs Ray: pip install -e ".[ray]"', file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    try:
        rows = _trials(args, ray)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    per = _per_engine(rows, args)
    out = _summary(args, per, rows, ray.__version__, load0)
    if args.json:
        print(json.dumps(out))
    else:
        _print_table(args, per, out)
    return 0 if out["same_results"] else 1


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="5.3")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--eval-every", type=int, default=10000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--ray-config", action="append", default=[], metavar="KEY=VALUE",
                    help="a Ray setting (integer value) for the Ray trials in place of "
                    "learning.engines.LOCAL_RAY_CONFIG's, e.g. worker_niceness=15 (Ray's default)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def _check(args) -> None:
    if args.case not in CASES:
        raise ValueError(f"unknown case {args.case!r}")
    if min(args.runs, args.steps, args.eval_every, args.jobs, args.repeats) < 1:
        raise ValueError("--runs, --steps, --eval-every, --jobs, --repeats must be >= 1")
    for item in args.ray_config:
        key, _, value = item.partition("=")
        try:
            LOCAL_RAY_CONFIG[key] = int(value)
        except ValueError:
            raise ValueError(f"--ray-config {item!r}: expected KEY=INTEGER") from None


def _trials(args, ray) -> list[dict]:
    """Every repeat on every engine, in ABBA order; a line per trial unless --json."""
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for k in range(args.repeats):
            order = ["process", "ray", "ray-warm"]
            for engine in (order if k % 2 == 0 else order[::-1]):
                rows.append(_trial(engine, args, tmp, k, ray))
                if not args.json:
                    r = rows[-1]
                    print(f"repeat {k} {engine:<9} wall {r['wall_s']:7.1f} s, inside the runs "
                          f"{r['in_runs_s']:7.1f} s, CPU {r['cpu_s']:6.1f} s (workers "
                          f"{r['workers_cpu_s']:.1f}, engine {r['engine_other_cpu_s']:.2f}, "
                          f"driver {r['driver_cpu_s']:.2f}), load {r['load_avg_1min']:.1f}, "
                          f"results {r['results']}", flush=True)
    return rows


def _trial(engine: str, args, tmp: Path, k: int, ray) -> dict:
    """One trial; "ray-warm" on a Ray started before it (and shut down after)."""
    if engine != "ray-warm":
        return one(engine, args, tmp, k)
    start_ray(args.jobs)  # as the engine starts it
    try:
        return one(engine, args, tmp, k)
    finally:
        ray.shutdown()


def _per_engine(rows: list[dict], args) -> dict[str, dict]:
    """Each engine's mean wall time [s], time inside and outside the runs, time per run."""
    per: dict[str, dict] = {}
    for engine in ("process", "ray", "ray-warm"):
        w = [r["wall_s"] for r in rows if r["engine"] == engine]
        inside = [r["in_runs_s"] for r in rows if r["engine"] == engine]
        # outside the runs: wall time minus the runs' own time spread over the jobs (start,
        # scheduling, results, shutdown), less sensitive to a drifting machine load
        outside = [r["wall_s"] - r["in_runs_s"] / min(args.jobs, args.runs)
                   for r in rows if r["engine"] == engine]
        per[engine] = {"wall_s": float(np.mean(w)), "wall_all_s": w,
                       "in_runs_s": float(np.mean(inside)),
                       "outside_runs_s": float(np.mean(outside)),
                       "per_run_s": float(np.mean(w)) * args.jobs / args.runs}
        for key in _CPU_KEYS:  # CPU seconds, less sensitive to the machine's load
            per[engine][key] = float(np.mean([r[key] for r in rows if r["engine"] == engine]))
    return per


_CPU_KEYS = ("workers_cpu_s", "engine_other_cpu_s", "driver_cpu_s", "cpu_s")


def _summary(args, per: dict[str, dict], rows: list[dict], ray_version: str,
             load0: float) -> dict:
    """The JSON object: the set-up, each engine's means, the Ray engines' overheads."""
    base = per["process"]["wall_s"]
    same = len({r["results"] for r in rows}) == 1
    out = {"benchmark": "engines", "case": args.case, "runs": args.runs, "steps": args.steps,
           "jobs": args.jobs, "repeats": args.repeats, "software_version": __version__,
           "ray_version": ray_version, "cpus": os.cpu_count(), "load_avg_1min": load0,
           "load_avg_1min_end": os.getloadavg()[0], "same_results": same, "rows": [
               {"engine": e, "runs": args.runs, **v} for e, v in per.items()],
           "trials": rows}
    run_s = per["process"]["in_runs_s"] / args.runs  # one run's own time on the pool
    for e in ("ray", "ray-warm"):
        key = "" if e == "ray" else "_warm"
        out[f"overhead{key}_per_run_s"] = (per[e]["wall_s"] - base) / args.runs
        out[f"overhead{key}_fraction"] = (per[e]["wall_s"] - base) / base
        extra = (per[e]["outside_runs_s"] - per["process"]["outside_runs_s"]) / args.runs
        out[f"outside_overhead{key}_per_run_s"] = extra
        out[f"outside_overhead{key}_fraction_of_run"] = extra / run_s
        cpu = per[e]["cpu_s"] - per["process"]["cpu_s"]
        out[f"cpu_overhead{key}_per_run_s"] = cpu / args.runs
        out[f"cpu_overhead{key}_fraction"] = cpu / per["process"]["cpu_s"]
    out["ray_config"] = dict(LOCAL_RAY_CONFIG)
    return out


def _print_table(args, per: dict[str, dict], out: dict) -> None:
    base = per["process"]["wall_s"]
    print(f"{args.runs} runs of {args.case} x {args.steps} steps, {args.jobs} at a time, "
          f"mean of {args.repeats} (load {out['load_avg_1min']:.1f} -> "
          f"{out['load_avg_1min_end']:.1f} on {out['cpus']} cpus, Ray {out['ray_version']})")
    print(f"{'engine':<10}{'wall s':>9}{'in runs s':>11}{'outside s':>11}{'overhead/run s':>16}"
          f"{'overhead':>10}{'outside/run s':>15}")
    for e, v in per.items():
        ov = (v["wall_s"] - base) / args.runs
        extra = (v["outside_runs_s"] - per["process"]["outside_runs_s"]) / args.runs
        print(f"{e:<10}{v['wall_s']:>9.1f}{v['in_runs_s']:>11.1f}{v['outside_runs_s']:>11.1f}"
              f"{ov:>16.2f}{100 * (v['wall_s'] - base) / base:>9.1f}%{extra:>15.2f}")
    print(f"CPU time [s] (user + system){'workers':>12}{'engine':>9}{'driver':>9}{'all':>9}"
          f"{'overhead':>10}")
    for e, v in per.items():
        ov = 100 * (v["cpu_s"] - per["process"]["cpu_s"]) / per["process"]["cpu_s"]
        print(f"{e:<28}{v['workers_cpu_s']:>12.2f}{v['engine_other_cpu_s']:>9.2f}"
              f"{v['driver_cpu_s']:>9.2f}{v['cpu_s']:>9.2f}{ov:>9.1f}%")
    print("results.json (without wall times) identical on every engine: "
          + ("yes" if out["same_results"] else "NO"))


if __name__ == "__main__":
    sys.exit(main())
