#!/usr/bin/env python3
"""Benchmark: what a Gymnasium environment step costs over a bare simulation step.

    python scripts/bench_env.py                  # table
    python scripts/bench_env.py --json           # one JSON object
    python scripts/bench_env.py --out bench.json # table, and the JSON in a file

Per case, the same random integer commands (in [-20, 20], never [0, 0]) drive

- ``bare``: the simulation as reproduce.py's learning loop uses it for one control step:
  ``sensors.begin_step``, ``robot.drive``, ``sensors.displacement``, ``sensors.target_vector``
  (and ``read_proximity`` and ``in_contact`` in the arena, where the env observes IR and
  charges contacts);
- ``drive``: ``robot.drive`` alone (the simulation's motion and nothing else);
- ``env``: ``KheperaEnv.step`` (the environment as built by its constructor);
- ``gym.make``: ``step`` of ``gym.make(ID)`` (adds Gymnasium's OrderEnforcing and
  PassiveEnvChecker wrappers).

Episodes do not end during a timed block (no arrival radius, no step cap). Times are CPU time
of this process (``time.process_time``: on a shared machine the wall clock mostly measures
the wait for a core). The blocks of the four loops alternate, ``--repeats`` times, and the
median per step is reported, so a load change hits all of them alike. Overheads are
env / bare - 1.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

CASES = {
    "kinematic_open": ("khepera/Homing-v0", dict(backend="kinematic"), 5000),
    "kinematic_arena": ("khepera/Arena-v0", dict(backend="kinematic"), 500),
    "dynamic_open": ("khepera/Homing-v0", dict(backend="dynamic"), 40),
}


def _commands(n: int, seed: int) -> list[tuple[int, int]]:
    c = np.random.default_rng(seed).integers(-20, 21, size=(n, 2))
    c[(c[:, 0] == 0) & (c[:, 1] == 0)] = (1, 1)
    return [(int(a), int(b)) for a, b in c]


def bench_case(env_id: str, kwargs: dict, steps: int, repeats: int, seed: int) -> dict:
    import gymnasium as gym

    import khepera.envs  # noqa: F401

    cmds = _commands(steps, seed)
    acts = [np.array(c, dtype=np.float32) for c in cmds]
    kw = dict(kwargs, seed=seed, arrival_radius=0.0)
    wrapped = gym.make(env_id, **kw)
    raw = gym.make(env_id, **kw).unwrapped
    bare_env = gym.make(env_id, **kw).unwrapped  # only its simulation is used
    for e in (wrapped, raw):
        e.reset(seed=seed)
        e.reset(options={"max_steps": 10**9})
    times = _time_blocks(bare_env, raw, wrapped, cmds, acts, repeats)
    for e in (wrapped, raw, bare_env):
        e.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"env_id": env_id, **kwargs, "steps_per_block": steps, "repeats": repeats,
            **{f"{k}_us": v * 1e6 for k, v in med.items()},
            "env_overhead_vs_bare": med["env"] / med["bare"] - 1.0,
            "gym_make_overhead_vs_bare": med["gym.make"] / med["bare"] - 1.0,
            "env_overhead_vs_drive": med["env"] / med["drive"] - 1.0}


def _time_blocks(bare_env, raw, wrapped, cmds: list[tuple[int, int]], acts: list,
                 repeats: int) -> dict[str, list[float]]:
    """CPU time [s] per step of each loop over ``cmds`` (bare simulation step, drive alone;
    ``acts``, the same as actions: the env, the env from gym.make), their blocks alternating
    ``repeats`` times."""
    steps = len(cmds)
    sim = bare_env.sim
    robot, sensors = sim.robot, sim.sensors
    arena = sim.bounds is not None
    t = bare_env.step_time

    def recentre(e) -> None:
        # keep the robot near the middle of the world between blocks (all loops alike)
        e.reset(options={"start": True, "max_steps": 10**9})

    def run_bare() -> float:
        robot.place(*sim.world.robot_start)
        target = (0.1, 0.1)
        t0 = time.process_time()
        for left, right in cmds:
            sensors.begin_step()
            robot.drive(left, right, t)
            sensors.displacement()
            sensors.target_vector(target)
            if arena:
                robot.read_proximity()
                robot.in_contact  # noqa: B018
        return (time.process_time() - t0) / steps

    def run_drive() -> float:
        robot.place(*sim.world.robot_start)
        t0 = time.process_time()
        for left, right in cmds:
            robot.drive(left, right, t)
        return (time.process_time() - t0) / steps

    def run_env(e) -> float:
        recentre(e)
        step = e.step
        t0 = time.process_time()
        for a in acts:
            step(a)
        return (time.process_time() - t0) / steps

    times: dict[str, list[float]] = {"bare": [], "drive": [], "env": [], "gym.make": []}
    for _ in range(repeats):
        times["bare"].append(run_bare())
        times["env"].append(run_env(raw))
        times["drive"].append(run_drive())
        times["gym.make"].append(run_env(wrapped))
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated of {list(CASES)}")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the block lengths")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object, no table")
    ap.add_argument("--out", default=None, metavar="PATH", help="write the JSON to PATH")
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in names if c not in CASES]
    if bad or args.repeats < 1 or args.scale <= 0:
        print(f"error: unknown case(s) {bad}" if bad else "error: --repeats >= 1, --scale > 0",
              file=sys.stderr)
        return 2
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        print('error: needs the [gym] extra: pip install -e ".[gym]"', file=sys.stderr)
        return 2
    rows = {}
    say = (lambda *a, **k: None) if args.json else print
    say(f"{'case':<16} {'bare [us]':>10} {'drive [us]':>10} {'env [us]':>10} "
          f"{'gym.make':>10} {'env/bare':>9} {'make/bare':>9} {'env/drive':>9}")
    for name in names:
        env_id, kw, steps = CASES[name]
        r = bench_case(env_id, kw, max(1, int(steps * args.scale)), args.repeats, args.seed)
        rows[name] = r
        say(f"{name:<16} {r['bare_us']:>10.1f} {r['drive_us']:>10.1f} {r['env_us']:>10.1f} "
              f"{r['gym.make_us']:>10.1f} {100 * r['env_overhead_vs_bare']:>+8.1f}% "
              f"{100 * r['gym_make_overhead_vs_bare']:>+8.1f}% "
              f"{100 * r['env_overhead_vs_drive']:>+8.1f}%", flush=True)
    out = {"cases": rows, "load_average": os.getloadavg(), "cpu_count": os.cpu_count()}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
        say(f"wrote {args.out}")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
