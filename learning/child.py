"""A Ray task's work, run in a child process of the task: outside Ray's worker process.

Why: a run made inside a Ray worker took 1.5-6.6 % more of its own CPU time than the same run in
a process-pool worker, while the same run in a plain child process of the task matched the
pool's (docs/RESULTS.md, "Ray against the process pool"): the cost comes with Ray's core
library (its threads, its event loop) in the run's process. So a Ray task
(:mod:`learning.engines`) hands its call to a :class:`Child`: one per Ray worker, started by
its first task and kept while the worker lives, a plain Python that does not load Ray. A Ray
Tune trial does the same through :func:`run_in_child`.

The call crosses as bytes that the caller pickled; the Ray worker passes them on unread, so it
never imports the work's modules (the child imports them, once).

Frames on two pipes, each an 8-byte length and then that many bytes of pickle:

- task -> child: ``(fn, item, pin, hint)``: run ``fn(item, progress)``
  (:func:`learning.engines._timed_call`);
- child -> task: ``("steps", n)`` as ``fn`` reports ``n`` more steps (at least
  ``engines.PROGRESS_EVERY`` at a time), then ``("done", bytes)``: the pickle of
  (result, the task's times), or ``("error", bytes)``: the pickle of the exception ``fn`` raised.

The child dies with the Ray worker (SIGTERM from the kernel, also when the worker is killed, as
a cancelled task's is), and ends when the worker closes its pipe.
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import subprocess
import sys
import traceback
from collections.abc import Iterator
from typing import IO, Any

_HEADER = struct.Struct("<Q")


def send(f: IO[bytes], obj: Any) -> None:
    """Write one frame holding ``obj``'s pickle."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(_HEADER.pack(len(data)) + data)
    f.flush()


def receive(f: IO[bytes]) -> Any:
    """Read one frame; EOFError if the other side has closed its end (or died)."""
    head = f.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError
    (n,) = _HEADER.unpack(head)
    data = f.read(n)
    if len(data) < n:
        raise EOFError
    return pickle.loads(data)


class Child:
    """One child process that runs calls (:func:`main`), started now."""

    def __init__(self) -> None:
        to_child, to_parent = os.pipe(), os.pipe()
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "learning.child", str(to_child[0]), str(to_parent[1]),
             str(os.getpid())], pass_fds=(to_child[0], to_parent[1]), env=env,
            stdin=subprocess.DEVNULL)
        os.close(to_child[0])
        os.close(to_parent[1])
        self.to = os.fdopen(to_child[1], "wb")
        self.frm = os.fdopen(to_parent[0], "rb")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def call(self, blob: bytes) -> Iterator[tuple[str, Any]]:
        """Hand the child one call (``blob``: the pickle of ``(fn, item, pin, hint)``) and
        yield its frames up to and including its ("done", ...) or ("error", ...) one.
        RuntimeError if the child dies first. If the caller stops reading before the last
        frame, the child is ended (its frames would reach the next call)."""
        answered = False
        try:
            self.to.write(_HEADER.pack(len(blob)) + blob)
            self.to.flush()
            while not answered:
                frame = receive(self.frm)
                answered = frame[0] != "steps"
                yield frame
        except (EOFError, BrokenPipeError):
            code = self.proc.wait()
            raise RuntimeError(f"the run's child process (pid {self.proc.pid}) died "
                               f"with exit code {code}") from None
        finally:
            if not answered:
                self.close()

    def close(self) -> None:
        """End the child (it exits when its pipe closes; killed if it is busy)."""
        for f in (self.to, self.frm):
            try:
                f.close()
            except OSError:
                pass
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


_CHILD: list[Child] = []  # this Ray worker's child, once started


def worker_child() -> Child:
    """This process's child, started on first use and again if it has died."""
    if _CHILD and not _CHILD[0].alive():
        _CHILD.pop().close()
    if not _CHILD:
        _CHILD.append(Child())
    return _CHILD[0]


def run_in_child(fn, item: Any) -> Any:
    """``fn(item, None)`` in this process's child (:func:`worker_child`): its result, or the
    exception it raised, raised here. For work that runs in a Ray worker outside
    :mod:`learning.engines` (Ray Tune's trials, ``scripts/sweep.py``)."""
    blob = pickle.dumps((fn, item, None, 0), protocol=pickle.HIGHEST_PROTOCOL)
    for kind, payload in worker_child().call(blob):
        if kind == "done":
            return pickle.loads(payload)[0]
        if kind == "error":
            raise pickle.loads(payload)
    raise RuntimeError("the run's child process answered nothing")  # not reached


def _error_blob(exc: BaseException) -> bytes:
    """The pickle of ``exc``, or of a RuntimeError with its traceback if it cannot be."""
    try:
        return pickle.dumps(exc)
    except Exception:  # noqa: BLE001 - any exception type may fail to pickle
        text = "".join(traceback.format_exception(exc))
        return pickle.dumps(RuntimeError(f"in the run's child process:\n{text}"))


def main(argv: list[str]) -> int:
    """The child: run the calls that arrive on fd ``argv[0]``, answer on fd ``argv[1]``;
    ``argv[2]``: the parent's pid."""
    from .engines import _batched, _die_with_parent, _timed_call

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the task's caller cancels the task
    _die_with_parent()
    if os.getppid() != int(argv[2]):  # the parent died before that took effect
        return 0
    frm, to = os.fdopen(int(argv[0]), "rb"), os.fdopen(int(argv[1]), "wb")
    while True:
        try:
            fn, item, pin, hint = receive(frm)
        except EOFError:
            return 0
        progress, flush = _batched(lambda n: send(to, ("steps", n)))
        try:
            result = _timed_call(fn, item, progress, pin, hint)
            flush()
            send(to, ("done", pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)))
        except Exception as exc:  # noqa: BLE001 - passed on to the caller, which raises it
            send(to, ("error", _error_blob(exc)))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
