"""Round-trip time of SerCom queries against the emulator, and the overhead beyond the wire.

    python scripts/bench_hil.py [--queries N] [--bauds none,38400,9600] [--commands N,E]
        [--transports tcp,pty] [--idle-physics kinematic,dynamic] [--idle-worlds open,arena]
        [--idle-speedups 1,10] [--idle S] [--idle-queries N] [--json]

Starts ``python -m hil.emulator`` (a separate process, as a robot is) for each transport and
baud setting, sends N queries through :class:`hil.link.SerComLink`, and reports per query the
mean and 95th percentile round trip and the overhead: round trip minus the emulated wire time
(11 bits per character at 8N2, request plus reply; 0 with the baud delay off). Target: overhead
<= 1 ms. The overhead includes the emulator answering from the simulation (``N`` casts IR rays
in PyBullet; ``E`` is nearly free).

Latency after an idle line: per physics, world and emulator speedup, the robot spinning on the
spot (``D,3,-3``), the client leaves the line idle for ``--idle`` s and then times one ``H``
query (pty, no baud delay), ``--idle-queries`` times: p50 and p95 of that reply time. This is
what a client with a 50 ms timeout meets after a pause (an emulator that simulates only when a
command arrives answers late there). Target: a few ms.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hil.emulator import wire_time
from hil.link import SerComLink
from hil.sercom import encode, encode_reply
from khepera import __version__

ROOT = Path(__file__).resolve().parents[1]


def start_emulator(transport: str, baud: int | None, extra: tuple[str, ...] = ()
                   ) -> tuple[subprocess.Popen, str]:
    args = [sys.executable, "-m", "hil.emulator", "--seed", "0", *extra]
    args += ["--pty"] if transport == "pty" else ["--listen", "127.0.0.1:0"]
    if baud:
        args += ["--baud", str(baud)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    url = proc.stdout.readline().strip()
    if not url:
        proc.kill()
        raise OSError(f"emulator did not start: {proc.stderr.read().strip()}")
    return proc, url


def measure(url: str, baud: int | None, cmd: str, n: int) -> dict:
    with SerComLink(url, baud=baud or 115200, timeout=1.0, retries=0) as link:
        for _ in range(10):  # warm up
            link.query(cmd)
        rtt = np.empty(n)
        wire = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            values = link.query(cmd)
            rtt[i] = time.perf_counter() - t0
            wire[i] = wire_time(len(encode(cmd)) + len(encode_reply(cmd, *values)), baud)
    over = rtt - wire
    return {"command": cmd, "queries": n, "mean_ms": 1e3 * rtt.mean(),
            "p95_ms": 1e3 * float(np.percentile(rtt, 95)), "wire_ms": 1e3 * wire.mean(),
            "overhead_mean_ms": 1e3 * over.mean(),
            "overhead_p95_ms": 1e3 * float(np.percentile(over, 95))}


def measure_idle(url: str, idle: float, n: int, speedup: float, cmd: str = "H") -> dict:
    """Reply time [ms] of ``cmd`` after the line was idle ``idle`` s, robot spinning at 3
    units per wheel (no motor noise); ``robot_time_ratio``: robot time the counters show
    over wall time x speedup (1: the emulator kept real time; < 1: robot time slipped)."""
    with SerComLink(url, baud=115200, timeout=1.0, retries=0) as link:
        link.query("D", 3, -3)
        for _ in range(5):  # warm up
            link.query(cmd)
        start_enc, start = link.query("H"), time.perf_counter()
        rtt = np.empty(n)
        for i in range(n):
            time.sleep(idle)
            t0 = time.perf_counter()
            link.query(cmd)
            rtt[i] = time.perf_counter() - t0
        enc, wall = link.query("H"), time.perf_counter() - start
        link.query("D", 0, 0)
    pulses = (abs(enc[0] - start_enc[0]) + abs(enc[1] - start_enc[1])) / 2
    return {"command": cmd, "queries": n, "idle_s": idle,
            "p50_ms": 1e3 * float(np.percentile(rtt, 50)),
            "p95_ms": 1e3 * float(np.percentile(rtt, 95)), "max_ms": 1e3 * float(rtt.max()),
            "robot_time_ratio": pulses / 3 * 0.010 / (wall * speedup)}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        bauds, commands, transports, idle_physics, idle_worlds, idle_speedups = _settings(args)
        rows = _roundtrip_rows(args, transports, bauds, commands)
        idle_rows = _idle_rows(args, idle_physics, idle_worlds, idle_speedups)
    except (ValueError, OSError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    result = {"benchmark": "hil_roundtrip", "software_version": __version__,
              "python": platform.python_version(), "cpus": os.cpu_count(),
              "load_avg_1min": os.getloadavg()[0], "target_overhead_ms": 1.0, "rows": rows,
              "idle_rows": idle_rows}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_tables(args, result)
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--queries", type=int, default=300, help="queries per case without baud delay")
    ap.add_argument("--baud-queries", type=int, default=60, help="queries per case with delay")
    ap.add_argument("--bauds", default="none,38400,9600")
    ap.add_argument("--commands", default="N,E")
    ap.add_argument("--transports", default="tcp,pty")
    ap.add_argument("--idle-physics", default="kinematic,dynamic",
                    help="physics modes of the idle-line latency table ('' to skip it)")
    ap.add_argument("--idle-worlds", default="open,arena")
    ap.add_argument("--idle-speedups", default="1,10")
    ap.add_argument("--idle", type=float, default=0.2, help="idle time before each query [s]")
    ap.add_argument("--idle-queries", type=int, default=30)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def _settings(args) -> tuple[list, list[str], list[str], list[str], list[str], list[float]]:
    """The comma-separated lists of the command line (bauds: None = no baud delay), checked."""
    bauds = [None if b.strip().lower() in ("none", "0", "off") else int(b)
             for b in args.bauds.split(",")]
    commands = [c.strip() for c in args.commands.split(",")]
    transports = [t.strip() for t in args.transports.split(",")]
    if any(t not in ("tcp", "pty") for t in transports):
        raise ValueError(f"--transports {args.transports}: use tcp and/or pty")
    if any(c not in ("B", "E", "H", "K", "N", "O") for c in commands):
        raise ValueError(f"--commands {args.commands}: use read commands B,E,H,K,N,O")
    idle_physics = [p.strip() for p in args.idle_physics.split(",") if p.strip()]
    idle_worlds = [w.strip() for w in args.idle_worlds.split(",") if w.strip()]
    idle_speedups = [float(x) for x in args.idle_speedups.split(",") if x.strip()]
    if not (args.idle >= 0 and args.idle_queries >= 1):
        raise ValueError("--idle must be >= 0 and --idle-queries >= 1")
    return bauds, commands, transports, idle_physics, idle_worlds, idle_speedups


def _roundtrip_rows(args, transports: list[str], bauds: list, commands: list[str]) -> list[dict]:
    """The round-trip table: one emulator per transport and baud, every command through it."""
    rows = []
    for transport in transports:
        for baud in bauds:
            proc, url = start_emulator(transport, baud)
            try:
                for cmd in commands:
                    n = args.baud_queries if baud else args.queries
                    rows.append({"transport": transport, "baud": baud,
                                 **measure(url, baud, cmd, n)})
            finally:
                proc.terminate()
                proc.wait(10)
    return rows


def _idle_rows(args, physics_modes: list[str], worlds: list[str],
               speedups: list[float]) -> list[dict]:
    """The idle-line table: one emulator (pty, no motor noise) per physics, world, speedup."""
    rows = []
    for physics in physics_modes:
        for world in worlds:
            for speedup in speedups:
                extra = ("--physics", physics, "--world", world, "--speedup", f"{speedup:g}",
                         "--robot", "motor_noise=0")
                proc, url = start_emulator("pty", None, extra)
                try:
                    rows.append({"physics": physics, "world": world, "speedup": speedup,
                                 **measure_idle(url, args.idle, args.idle_queries, speedup)})
                finally:
                    proc.terminate()
                    proc.wait(10)
    return rows


def _print_tables(args, result: dict) -> None:
    print(f"{'transport':<9} {'baud':>6} {'cmd':>3} {'n':>4} {'mean ms':>8} {'p95 ms':>8} "
          f"{'wire ms':>8} {'over ms':>8} {'over p95':>8}")
    for r in result["rows"]:
        print(f"{r['transport']:<9} {r['baud'] or 'off':>6} {r['command']:>3} {r['queries']:>4} "
              f"{r['mean_ms']:8.3f} {r['p95_ms']:8.3f} {r['wire_ms']:8.3f} "
              f"{r['overhead_mean_ms']:8.3f} {r['overhead_p95_ms']:8.3f}")
    if result["idle_rows"]:
        print(f"\nreply after an idle line ({args.idle:g} s, robot spinning, pty, no baud delay)")
        print(f"{'physics':<9} {'world':<6} {'speedup':>7} {'cmd':>3} {'n':>4} {'p50 ms':>8} "
              f"{'p95 ms':>8} {'max ms':>8} {'robot t':>7}")
        for r in result["idle_rows"]:
            print(f"{r['physics']:<9} {r['world']:<6} {r['speedup']:7g} {r['command']:>3} "
                  f"{r['queries']:>4} {r['p50_ms']:8.2f} {r['p95_ms']:8.2f} {r['max_ms']:8.2f} "
                  f"{r['robot_time_ratio']:7.3f}")
        print("(robot t: robot time over wall time x speedup; < 1: the emulator fell behind)")
    print(f"(load average {result['load_avg_1min']:.2f} on {result['cpus']} cpus; target "
          f"overhead <= 1 ms)")


if __name__ == "__main__":
    sys.exit(main())
