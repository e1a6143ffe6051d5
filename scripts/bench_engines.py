#!/usr/bin/env python3
"""Ray against the process pool: the same runs on both engines, side by side in one invocation.

    python scripts/bench_engines.py --case 5.3 --runs 2 --steps 100000 --repeats 2 [--json]

Each repeat runs ``--runs`` runs of ``--case`` (``--jobs`` at a time, default 2) on the process
pool, on a Ray started for the call ("ray", as ``reproduce.py --engine ray`` does: its start
and shutdown included) and on a Ray already running ("ray-warm", as on a cluster), in ABBA
order over the repeats so that a drifting machine load falls on all of them alike. Prints the
wall time of each, the time inside the runs (results' wall_time_s), the overhead per run
against the pool, the time outside the runs (wall time minus the runs' own time spread over the
jobs: start, scheduling, results, shutdown; less sensitive to a drifting load than the wall time)
and whether every engine wrote the same results.json (without wall times).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fingerprint import _strip  # results.json without wall times (scripts/ is on the path)

from khepera import __version__
from khepera.params import RobotParams
from learning.presets import CASES
from learning.runs import run_case


def one(engine: str, args, tmp: Path, k: int) -> dict:
    case = CASES[args.case]
    out = tmp / f"{engine}_{k}"
    t0 = time.perf_counter()
    res = run_case(case, args.runs, args.steps, args.eval_every, 0, "kinematic", RobotParams(),
                   out, jobs=args.jobs, progress_bar=False,
                   engine="process" if engine == "process" else "ray", resume=False)
    wall = time.perf_counter() - t0
    digest = hashlib.sha256(json.dumps(_strip(res), sort_keys=True).encode()).hexdigest()[:16]
    return {"engine": engine, "repeat": k, "wall_s": wall,
            "in_runs_s": float(sum(r["wall_time_s"] for r in res["runs"])), "results": digest}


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
    rows = _trials(args, ray)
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
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def _check(args) -> None:
    if args.case not in CASES:
        raise ValueError(f"unknown case {args.case!r}")
    if min(args.runs, args.steps, args.eval_every, args.jobs, args.repeats) < 1:
        raise ValueError("--runs, --steps, --eval-every, --jobs, --repeats must be >= 1")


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
                          f"{r['in_runs_s']:7.1f} s, results {r['results']}", flush=True)
    return rows


def _trial(engine: str, args, tmp: Path, k: int, ray) -> dict:
    """One trial; "ray-warm" on a Ray started before it (and shut down after)."""
    if engine != "ray-warm":
        return one(engine, args, tmp, k)
    import logging

    os.environ.pop("RAY_ADDRESS", None)
    ray.init(address="local", num_cpus=args.jobs, include_dashboard=False,
             logging_level=logging.WARNING, log_to_driver=False)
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
    return per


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
    print("results.json (without wall times) identical on every engine: "
          + ("yes" if out["same_results"] else "NO"))


if __name__ == "__main__":
    sys.exit(main())
