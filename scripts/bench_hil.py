"""Round-trip time of SerCom queries against the emulator, and the overhead beyond the wire.

    python scripts/bench_hil.py [--queries N] [--bauds none,38400,9600] [--commands N,E]
        [--transports tcp,pty] [--json]

Starts ``python -m hil.emulator`` (a separate process, as a robot is) for each transport and
baud setting, sends N queries through :class:`hil.link.SerComLink`, and reports per query the
mean and 95th percentile round trip and the overhead: round trip minus the emulated wire time
(11 bits per character at 8N2, request plus reply; 0 with the baud delay off). Target: overhead
<= 1 ms. The overhead includes the emulator answering from the simulation (``N`` casts IR rays
in PyBullet; ``E`` is nearly free).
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


def start_emulator(transport: str, baud: int | None) -> tuple[subprocess.Popen, str]:
    args = [sys.executable, "-m", "hil.emulator", "--seed", "0"]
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--queries", type=int, default=300, help="queries per case without baud delay")
    ap.add_argument("--baud-queries", type=int, default=60, help="queries per case with delay")
    ap.add_argument("--bauds", default="none,38400,9600")
    ap.add_argument("--commands", default="N,E")
    ap.add_argument("--transports", default="tcp,pty")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    try:
        bauds = [None if b.strip().lower() in ("none", "0", "off") else int(b)
                 for b in args.bauds.split(",")]
        commands = [c.strip() for c in args.commands.split(",")]
        transports = [t.strip() for t in args.transports.split(",")]
        if any(t not in ("tcp", "pty") for t in transports):
            raise ValueError(f"--transports {args.transports}: use tcp and/or pty")
        if any(c not in ("B", "E", "H", "K", "N", "O") for c in commands):
            raise ValueError(f"--commands {args.commands}: use read commands B,E,H,K,N,O")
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
    except (ValueError, OSError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    result = {"benchmark": "hil_roundtrip", "software_version": __version__,
              "python": platform.python_version(), "cpus": os.cpu_count(),
              "load_avg_1min": os.getloadavg()[0], "target_overhead_ms": 1.0, "rows": rows}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{'transport':<9} {'baud':>6} {'cmd':>3} {'n':>4} {'mean ms':>8} {'p95 ms':>8} "
          f"{'wire ms':>8} {'over ms':>8} {'over p95':>8}")
    for r in rows:
        print(f"{r['transport']:<9} {r['baud'] or 'off':>6} {r['command']:>3} {r['queries']:>4} "
              f"{r['mean_ms']:8.3f} {r['p95_ms']:8.3f} {r['wire_ms']:8.3f} "
              f"{r['overhead_mean_ms']:8.3f} {r['overhead_p95_ms']:8.3f}")
    print(f"(load average {result['load_avg_1min']:.2f} on {result['cpus']} cpus; target "
          f"overhead <= 1 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
