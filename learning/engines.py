"""Where runs execute: a local process pool or Ray, behind one interface.

An engine maps a picklable, module-level function ``fn(item, progress)`` over items, calls
``progress(n)`` in the caller's process as the items report ``n`` more steps done, and
``done(index, result)`` as each item finishes (in completion order). On Ctrl-C (or SIGTERM,
where the caller maps it to KeyboardInterrupt) it stops what is still running and re-raises
KeyboardInterrupt; what the finished items returned has already gone to ``done``.

    engine = make_engine("ray", jobs=2)          # or "process"; address= an existing cluster
    engine.map(fn, items, progress=bar.update, done=collect)

``process``: forked local processes (``jobs`` of them, default: the cores). ``ray``: each item a
Ray task of one CPU, on a local Ray started for the call (``jobs`` CPUs) or on the cluster at
``address`` ("auto", "HOST:6379", "ray://HOST:10001"); needs ``pip install -e ".[ray]"``.
The same function on the same item returns the same result on either engine.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue as _queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

ENGINES = ("process", "ray")
PROGRESS_EVERY = 500  # steps a worker accumulates before it reports them

Progress = Callable[[int], None]
Done = Callable[[int, Any], None]


class Engine(Protocol):
    name: str

    def map(self, fn: Callable[[Any, Progress | None], Any], items: Sequence,
            progress: Progress | None = None, done: Done | None = None) -> None: ...


def make_engine(name: str = "process", jobs: int | None = None,
                address: str | None = None) -> Engine:
    """The engine called ``name`` ("process" or "ray"); one-line ValueError otherwise."""
    if name == "process":
        if address:
            raise ValueError("--address needs --engine ray")
        return ProcessEngine(jobs)
    if name == "ray":
        return RayEngine(jobs, address)
    raise ValueError(f"unknown engine {name!r} (known: {', '.join(ENGINES)})")


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interrupt of the caller so that it stops like Ctrl-C."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` (a KeyboardInterrupt) in the main thread while
    inside (unless the program already handles SIGTERM itself), so that a terminated caller
    stops its workers too."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _ignore_sigterm() -> None:
    """While cleaning up after an interrupt: a second SIGTERM must not cut it short."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _die_with_parent() -> None:
    """Linux: this worker gets SIGTERM when its parent dies (even by SIGKILL)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


# -- local processes ----------------------------------------------------------------------------

_QUEUE = None


def _worker_init(q) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler is not inherited
    _die_with_parent()
    global _QUEUE
    _QUEUE = q


def _batched(report: Callable[[int], None]) -> tuple[Progress, Callable[[], None]]:
    """A progress callable that passes counts on in batches, and its flush."""
    pending = [0]

    def progress(n: int) -> None:
        pending[0] += n
        if pending[0] >= PROGRESS_EVERY:
            report(pending[0])
            pending[0] = 0

    def flush() -> None:
        if pending[0]:
            report(pending[0])
            pending[0] = 0
    return progress, flush


def _process_call(fn, i, item):
    """Run one item in a worker; return (result, steps reported for it on the queue)."""
    if _QUEUE is None:
        return fn(item, None), 0
    sent = [0]

    def put(n: int) -> None:
        _QUEUE.put((i, n))
        sent[0] += n
    progress, flush = _batched(put)
    result = fn(item, progress)
    flush()
    return result, sent[0]


class _Tally:
    """Progress from the workers' queue, exact per item: when an item is done, what it sent
    and has not arrived yet is counted then, and what arrives later is ignored."""

    def __init__(self, q, progress: Progress | None) -> None:
        self.q, self.progress = q, progress
        self.got: dict[int, int] = {}
        self.closed: set[int] = set()

    def drain(self) -> None:
        while True:
            try:
                i, n = self.q.get_nowait()
            except _queue.Empty:
                return
            if i in self.closed:
                continue
            self.got[i] = self.got.get(i, 0) + n
            if self.progress is not None:
                self.progress(n)

    def close(self, i: int, sent: int) -> None:
        self.drain()
        rest = sent - self.got.pop(i, 0)
        self.closed.add(i)
        if rest > 0 and self.progress is not None:
            self.progress(rest)


class _EngineBase:
    """What both engines share: ``map(fn, items, progress, done)`` runs fn on every item (none:
    nothing to do) with SIGTERM raising like Ctrl-C; the engine's ``_map`` does the work."""

    def map(self, fn, items, progress=None, done=None) -> None:
        if not items:
            return
        with sigterm_as_interrupt():
            self._map(fn, items, progress, done)


def _start_method() -> str:
    """How the pool starts its workers: forked from this process, unless Ray's core library is
    loaded in it. A process forked from one that has run Ray can crash inside that library
    (seen: both workers of a pool segfaulting in ``_raylet.so`` in ``scripts/bench_engines.py``,
    whose pool trials follow Ray trials in one process); the workers then come from a clean
    fork server instead (the same results: a run depends only on its configuration)."""
    return "forkserver" if "ray._raylet" in sys.modules else "fork"


class ProcessEngine(_EngineBase):
    """Local worker processes (``jobs``, default: the cores), forked from this process
    (:func:`_start_method`)."""

    name = "process"

    def __init__(self, jobs: int | None = None) -> None:
        if jobs is not None and jobs < 1:
            raise ValueError("--jobs must be >= 1")
        self.jobs = jobs


    def _map(self, fn, items, progress, done) -> None:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        jobs = max(1, min(len(items), self.jobs or os.cpu_count() or 1))
        ctx = mp.get_context(_start_method())
        q = ctx.Queue()
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                   initargs=(q,))
        interrupted = False
        try:
            futures = {pool.submit(_process_call, fn, i, item): i
                       for i, item in enumerate(items)}
            tally = _Tally(q, progress)
            remaining = set(futures)
            while remaining:
                finished, remaining = wait(remaining, timeout=0.25, return_when=FIRST_COMPLETED)
                tally.drain()
                for f in finished:
                    result, sent = f.result()
                    tally.close(futures[f], sent)
                    if done is not None:
                        done(futures[f], result)
        except KeyboardInterrupt:
            interrupted = True
            _ignore_sigterm()
            procs = list((getattr(pool, "_processes", None) or {}).values())
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(5.0)
            raise
        finally:
            pool.shutdown(wait=not interrupted, cancel_futures=True)


# -- Ray ----------------------------------------------------------------------------------------

def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError('--engine ray needs Ray: pip install -e ".[ray]"') from None
    return ray


# Ray's own settings for a Ray this program starts (never for a cluster it joins):
# worker_niceness: Ray runs its workers at nice 15 by default so that its daemons always get
# the CPU before them. Here the workers are the runs, as the pool's workers are, and the pool's
# run at the caller's priority; at nice 15 they also lose the CPU to every other process of
# the caller's session (autogroup), e.g. reproduce.py's case 5.7 beside them, and the kernel
# moves them between the cores several times as often (measured: docs/RESULTS.md, "Ray
# against the process pool"). A cluster's workers keep what its ``ray start`` set
# (``RAY_worker_niceness=0 ray start ...``).
LOCAL_RAY_CONFIG = {"worker_niceness": 0}


def start_ray(jobs: int | None = None, address: str | None = None) -> None:
    """``ray.init``: join the cluster at ``address`` with only the options a running cluster
    accepts, or start a local Ray of ``jobs`` CPUs (default: the cores) with
    :data:`LOCAL_RAY_CONFIG`, no dashboard, never a cluster that RAY_ADDRESS happens to name."""
    ray = _ray()
    kw: dict = dict(logging_level=logging.WARNING, log_to_driver=False)
    if address:
        ray.init(address=address, **kw)
        return
    os.environ.pop("RAY_ADDRESS", None)
    ray.init(address="local", num_cpus=jobs or os.cpu_count() or 1, include_dashboard=False,
             _system_config=dict(LOCAL_RAY_CONFIG), **kw)


_COUNTER_CLS = None
_TASK = None


def _ray_parts():
    """The progress counter actor and the task, made once per process (Ray must be imported)."""
    global _COUNTER_CLS, _TASK
    if _TASK is None:
        ray = _ray()

        class Counter:
            def __init__(self) -> None:
                self.n = 0

            def add(self, n: int) -> None:
                self.n += n

            def take(self) -> int:
                n, self.n = self.n, 0
                return n

        def task(fn, item, counter):
            if counter is None:
                return fn(item, None)
            progress, flush = _batched(lambda n: counter.add.remote(n))
            result = fn(item, progress)
            flush()
            return result

        _COUNTER_CLS = ray.remote(num_cpus=0)(Counter)
        _TASK = ray.remote(num_cpus=1, max_retries=0)(task)
    return _COUNTER_CLS, _TASK


class RayEngine(_EngineBase):
    """Each item a Ray task of one CPU: a local Ray of ``jobs`` CPUs (default: the cores),
    started and shut down per call, or the running cluster at ``address``."""

    name = "ray"

    def __init__(self, jobs: int | None = None, address: str | None = None) -> None:
        _ray()  # a one-line error now if Ray is not installed
        if jobs is not None and jobs < 1:
            raise ValueError("--jobs must be >= 1")
        self.jobs = jobs
        self.address = address

    def init(self) -> bool:
        """Start or join Ray; True if this call started it (and so must shut it down)."""
        ray = _ray()
        if ray.is_initialized():
            return False
        start_ray(self.jobs, self.address)
        return True


    def _map(self, fn, items, progress, done) -> None:
        ray = _ray()
        main = threading.current_thread() is threading.main_thread()
        term = signal.getsignal(signal.SIGTERM) if main else None
        started = self.init()
        if main and term is not None:
            signal.signal(signal.SIGTERM, term)  # ray.init installs its own, which aborts
        refs: list = []
        try:
            counter_cls, task = _ray_parts()
            counter = counter_cls.remote() if progress is not None else None
            refs = [task.remote(fn, item, counter) for item in items]
            index = {ref: i for i, ref in enumerate(refs)}
            pending = list(refs)
            last = 0.0
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=0.25)
                for ref in ready:
                    result = ray.get(ref)
                    if done is not None:
                        done(index[ref], result)
                if counter is not None and (ready or time.monotonic() - last > 0.5):
                    progress(ray.get(counter.take.remote()))
                    last = time.monotonic()
            if counter is not None:
                progress(ray.get(counter.take.remote()))
        except KeyboardInterrupt:
            _ignore_sigterm()
            for ref in refs:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - finished or already gone
                    pass
            raise
        finally:
            if started:
                ray.shutdown()
