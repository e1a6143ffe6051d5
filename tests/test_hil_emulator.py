"""The SerCom emulator: its answers, its clock, its faults and its command line."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import hil.emulator as emulator_mod
from hil.emulator import BANNER, ERROR_LINE, Emulator, wire_time
from hil.link import SerComLink
from hil.sercom import ProtocolError, parse_reply
from khepera.params import RobotParams
from khepera.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    """Stands in for the emulator's ``time`` module: the tests move the wall clock."""

    def __init__(self):
        self.now = 100.0

    def monotonic(self):
        return self.now

    def sleep(self, s):
        self.now += s


@pytest.fixture
def sim():
    s = Simulation(world="open", params=RobotParams(motor_noise=0.0), seed=0)
    yield s
    s.close()


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr(emulator_mod, "time", c)
    return c


def test_answers(sim, clock):
    emu = Emulator(sim.robot)
    assert emu.handle(b"B") == b"b,5.02,5.01\r\n"
    assert emu.handle(b"D,4,-4") == b"d\r\n"
    assert emu.handle(b"E") == b"e,4,-4\r\n"
    assert emu.handle(b"D,0,0") == b"d\r\n"
    assert emu.handle(b"G,5,6") == b"g\r\n"
    assert emu.handle(b"H") == b"h,5,6\r\n"
    assert len(parse_reply("N", emu.handle(b"N"))) == 8
    assert len(parse_reply("O", emu.handle(b"O"))) == 8
    assert len(parse_reply("K", emu.handle(b"K"))) == 6
    emu.handle(b"L,1,2")
    assert emu.leds == [0, 1]
    for bad in (b"X", b"D,200,0", b"D,1", b"H,1", b"I,0"):
        assert emu.handle(bad) == ERROR_LINE
    assert list(emu.commands)[:2] == [b"B", b"D,4,-4"]


def test_clock_scaled_by_speedup(sim, clock):
    """0.1 s of wall clock at speedup 10 is 1 s of robot time: 10 units for 100 ticks."""
    emu = Emulator(sim.robot, speedup=10.0)
    emu.handle(b"G,0,0")
    emu.handle(b"D,10,-10")
    clock.now += 0.1
    left, right = parse_reply("H", emu.handle(b"H"))
    assert left == pytest.approx(1000, abs=15) and right == pytest.approx(-1000, abs=15)
    emu.handle(b"D,0,0")
    clock.now += 1e4  # an idle host: at most max_catchup seconds are simulated
    assert parse_reply("H", emu.handle(b"H")) == (left, right)


def test_faults(sim, clock):
    assert Emulator(sim.robot, drop=1.0).handle(b"B") == b""
    garbled = Emulator(sim.robot, garble=1.0, seed=2)
    for _ in range(10):
        with pytest.raises(ProtocolError):
            parse_reply("H", garbled.handle(b"H").split(b"\r\n")[0])
    silent = Emulator(sim.robot, silent_after=2)
    assert silent.handle(b"B") and silent.handle(b"B")
    assert silent.handle(b"D,3,3") == b""  # executed, not answered
    assert silent.speeds == (3, 3)
    first = Emulator(sim.robot, banner=True).handle(b"B")
    assert first.startswith(BANNER) and first.endswith(b"b,5.02,5.01\r\n")
    with pytest.raises(ValueError):
        Emulator(sim.robot, drop=1.5)


def test_fault_draws_reproducible(sim, clock):
    e1, e2 = Emulator(sim.robot, drop=0.5, seed=7), Emulator(sim.robot, drop=0.5, seed=7)
    assert [e1.handle(b"B") for _ in range(20)] == [e2.handle(b"B") for _ in range(20)]


def test_wire_time():
    assert wire_time(46, 9600) == pytest.approx(0.0527, abs=1e-4)  # SPEC §2
    assert wire_time(46, 38400) == pytest.approx(0.0132, abs=1e-4)
    assert wire_time(46, None) == 0.0


def start_cli(*args):
    proc = subprocess.Popen([sys.executable, "-m", "hil.emulator", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return proc, proc.stdout.readline().strip()


@pytest.mark.parametrize("mode", [["--pty"], ["--listen", "127.0.0.1:0"]])
def test_cli_serves_and_stops_on_sigterm(mode, tmp_path):
    log = tmp_path / "commands.log"
    proc, url = start_cli(*mode, "--speedup", "5", "--banner", "--log", str(log))
    try:
        assert url.startswith("/dev/") if mode == ["--pty"] else url.startswith("socket://127.")
        with SerComLink(url, baud=38400, timeout=1.0) as link:
            assert link.query("B") == ("5.02", "5.01")
            assert link.query("D", 0, 0) == ()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        assert log.read_text().splitlines() == ["B", "D,0,0"]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_bad_input_one_line_error():
    proc = subprocess.run([sys.executable, "-m", "hil.emulator", "--world", "/no/such.toml"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1
