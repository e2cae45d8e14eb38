"""Worker processes, each pinned to one core: a batch's shares tracked at a pinned core's speed.

Why processes and not threads: XLA's CPU client sizes its thread pool from the cores the
process may use when JAX starts, and splits each program's kernels over that pool. In a
process that may use every core, a program then costs more CPU time than in one pinned to a
core, and host threads of one process share the one pool (`benchmarks/README.md`, "Session
14"). A process pinned before JAX starts has a pool of one thread, and runs at a pinned
core's speed. The caller's process keeps its affinity, its threads and its settings.

A worker is `python -c _BOOT core` (`sys.executable`): it pins itself to `core`, imports the
package, takes the caller's JAX settings (x64 and the compile cache) and program store, and
answers requests read from its stdin with pickles written to its stdout:

- the first request is the caller's settings; each one after it is `(common, anchors,
  width, chunk, check)`, with `common` the pickled `(solver, homotopy, args)` (`payload`;
  a worker keeps the last one it unpickled, and reuses it while the bytes are the same),
  the anchors as NumPy, and `check` None or the residual tolerance with which the worker
  verifies its share itself (`_fresh.FreshMap.verify`, with its own trace of the map: the
  caller asks that only of a map whose trace any process makes the same way,
  `FreshMap.shared`);
- the answers are `("ready", pid)` once, then for each request `("progress", finished)`
  between compiled calls and `("done", result)` (the `TrackResult`, as NumPy) or
  `("error", line)`.

A worker ends when its stdin closes (`WorkerPool.close`, `close_workers`, or the caller's
process ending, however it ends); it is killed at the caller's exit and when the caller is
interrupted. Ctrl-C is ignored in it: the caller handles it. Its stderr is the caller's.

Homotopies travel by pickle. An equinox bound method (`problem.residual`) goes as its
module and the method's name; a map that cannot be pickled (a lambda, a closure), or that
a worker could not unpickle (a function or class of the caller's `__main__`: a script's, a
notebook's), is tracked in the caller's process, as without workers (`payload` returns
None).
"""

from __future__ import annotations

import atexit
import io
import os
import pickle
import queue
import subprocess
import sys
import threading
import time
import types
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import numpy as np

from . import _fresh, _stored
from ._options import count_from_env

# The JAX settings a worker copies from its caller before its first computation.
_SETTINGS = (
    "jax_enable_x64",
    "jax_enable_compilation_cache",
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)

# Pins the process before anything imports JAX, then serves requests (`_serve`).
_BOOT = (
    "import os, sys\n"
    "core = int(sys.argv[1])\n"
    "if hasattr(os, 'sched_setaffinity'):\n"
    "    os.sched_setaffinity(0, {core})\n"
    "from dockhomotopy._homotopy import _workers\n"
    "_workers._serve()\n"
)


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj):
        # equinox's bound methods do not pickle; their module and the method's name do.
        if isinstance(obj, eqx.Module) and type(obj).__name__ == "BoundMethod":
            return getattr, (obj.__self__, obj.__func__.__name__)
        # A script's or a notebook's own functions and classes pickle by name, but a
        # worker's `__main__` is not the caller's: they would not unpickle there.
        if isinstance(obj, (types.FunctionType, type)) and obj.__module__ == "__main__":
            raise pickle.PicklingError(f"{obj.__qualname__} is defined in __main__")
        return NotImplemented


def _settings() -> tuple[dict, object]:
    # What a worker copies from its caller: JAX's settings, and where programs are kept.
    return {name: getattr(jax.config, name) for name in _SETTINGS}, _stored.directory()


def _dumps(obj) -> bytes:
    buffer = io.BytesIO()
    _Pickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buffer.getvalue()


def payload(solver, homotopy, args) -> bytes | None:
    """The pickled `(solver, homotopy, args)` of a request, or None where any of them cannot
    be pickled (user code that is not importable by name)."""
    try:
        return _dumps((solver, homotopy, args))
    except Exception:  # what pickle raises for such objects varies: any means "cannot"
        return None


def _send(stream, message) -> None:
    stream.write(_dumps(message))
    stream.flush()


def _serve() -> None:
    # The worker's side. stdout is the channel: print() and libraries write to stderr.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's to handle
    inp = os.fdopen(os.dup(0), "rb")
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    settings, programs = pickle.load(inp)
    for name, value in settings.items():
        jax.config.update(name, value)
    from . import _batch  # here: `_batch` imports this module

    _stored.use_directory(programs)
    _send(out, ("ready", os.getpid()))
    last = (None, None)  # the last `common` unpickled, and what it unpickled to
    while True:
        try:
            request = pickle.load(inp)
        except EOFError:
            return
        common, anchors, width, chunk, check = request
        try:
            if common != last[0]:  # (a failed unpickle keeps the last, other bytes)
                last = (common, pickle.loads(common))
            solver, homotopy, args = last[1]
            share = jax.device_put(anchors)
            result = _batch.run_tiers(
                solver,
                homotopy,
                share,
                args,
                width,
                chunk,
                report=lambda finished: _send(out, ("progress", finished)),
            )
            if check is not None:
                # `fresh` keeps the trace (its key by `_stored.code_key`, kept too).
                traced = _fresh.fresh(_fresh.unpinned(homotopy), anchors.shape[1], args)
                result = traced.verify(result, share, check)
            _send(out, ("done", jax.tree_util.tree_map(np.asarray, result)))
        except Exception as e:  # reported to the caller, which tracks the share itself
            _send(out, ("error", f"{type(e).__name__}: {e}".splitlines()[0]))


class _Worker:
    # One process, and a thread that reads its answers into a queue.
    def __init__(self, core: int, settings: dict, programs):
        env = dict(os.environ, JAX_PLATFORMS="cpu")
        self.process = subprocess.Popen(
            [sys.executable, "-c", _BOOT, str(core)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        self.answers: queue.Queue = queue.Queue()
        self.ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        self.request((settings, programs))

    def _read(self):
        stream = self.process.stdout
        while True:
            try:
                message = pickle.load(stream)
            except Exception:  # EOF, or a worker that died mid-answer
                self.answers.put(("gone", None))
                return
            if message[0] == "ready":
                self.ready.set()
            else:
                self.answers.put(message)

    def request(self, message) -> bool:
        try:
            _send(self.process.stdin, message)
            return True
        except (OSError, ValueError):  # a worker that has gone
            return False

    def alive(self) -> bool:
        return self.process.poll() is None

    def close(self, kill: bool = False):
        try:
            self.process.stdin.close()
        except OSError:
            pass
        if kill:
            self.process.kill()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.process.stdout.close()  # the reader has seen the end of it: the worker is gone


class WorkerFailed(Exception):
    """A worker could not track its share (it died, or raised); the caller tracks it."""


class WorkerPool:
    """`count` worker processes, the i-th pinned to the i-th of `cores` (cycled). They start
    at once, in the background; `ready()` says when all have started."""

    def __init__(self, count: int, cores: Sequence[int]):
        self.settings = _settings()
        settings, programs = self.settings
        cores = list(cores)
        self.count = count
        self.served = 0  # batches tracked
        self.busy = threading.Lock()  # one batch at a time
        self.workers = [_Worker(cores[i % len(cores)], settings, programs) for i in range(count)]

    def ready(self, timeout: float = 0.0) -> bool:
        """Whether every worker has started and none has ended (waiting up to `timeout`
        seconds; a worker that ends while starting ends the wait)."""
        end = time.monotonic() + timeout
        while True:
            if any(not worker.alive() for worker in self.workers):
                return False
            if all(worker.ready.is_set() for worker in self.workers):
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(0.01)

    def track(
        self,
        common: bytes,
        shares: Sequence[np.ndarray],
        width: int,
        chunk: int,
        report: Callable[[int], None] | None = None,
        check: float | None = None,
    ) -> list | None:
        """Each share (`Float[ndarray, "M_i n"]`) tracked by its own worker; returns their
        `TrackResult`s as NumPy, in order, or None while another thread's batch holds the
        pool. With `check` (a residual tolerance), each worker verifies its share with its
        own trace of the map, as `FreshMap.verify` does. A share whose worker fails is
        `WorkerFailed` in the list, for the caller to track; Ctrl-C (or any exception here)
        kills the workers and propagates."""
        if not self.busy.acquire(blocking=False):
            return None
        try:
            return self._track(common, shares, width, chunk, report, check)
        finally:
            self.busy.release()

    def _track(self, common, shares, width, chunk, report, check):
        workers = self.workers[: len(shares)]
        outcomes: list = [None] * len(shares)
        finished = [0] * len(shares)
        for i, (worker, share) in enumerate(zip(workers, shares)):
            if not worker.request((common, np.asarray(share), width, chunk, check)):
                outcomes[i] = WorkerFailed("the worker has gone")
        try:
            while any(o is None for o in outcomes):
                for i, worker in enumerate(workers):
                    if outcomes[i] is not None:
                        continue
                    try:
                        kind, value = worker.answers.get(timeout=0.05)
                    except queue.Empty:
                        continue
                    if kind == "progress":
                        finished[i] = value
                        if report is not None:
                            report(sum(finished))
                    elif kind == "done":
                        outcomes[i] = value
                    else:
                        outcomes[i] = WorkerFailed(value or "the worker has gone")
        except BaseException:
            self.close(kill=True)  # their shares are not wanted any more
            raise
        self.served += 1
        return outcomes

    def close(self, kill: bool = False) -> None:
        """End every worker: each exits when its stdin closes (killed if it has not within
        5 s), or at once with `kill`."""
        for worker in self.workers:
            worker.close(kill)


WORKERS_ENV = "DOCKHOMOTOPY_WORKERS"
"""`DOCKHOMOTOPY_WORKERS=K` sets the workers of a call that names none (0: the opt-out)."""

AFTER_SECONDS = 2.0
"""The automatic choice starts the workers once this process has spent this long in warm
calls they could have served (calls that compiled no tracker program: a compiling call's
time is mostly compiling, which workers would have to do too). A process that tracks that
long likely tracks more, while a short run (one command, one batch of each problem)
never pays their start."""

MIN_WORKER_SHARE = 32
"""The fewest anchors per worker of the automatic choice."""

WORKER_BYTES = 1 << 30
"""The memory the automatic choice asks to be available per worker: each holds its own JAX
and compiled programs (about 0.55-0.6 GB after Example 1 at 1024 anchors, on Linux)."""

CAN_PIN = hasattr(os, "sched_setaffinity")
"""Whether a worker can pin itself to a core (Linux): the automatic choice needs it, since
an unpinned worker is no faster than a thread."""

_lock = threading.Lock()
_state: dict = {"pool": None, "tracked": 0.0}


def workers_env() -> int | None:
    """`$DOCKHOMOTOPY_WORKERS` as a count (None where unset); a one-line `ValueError` for a
    value that is not an integer >= 0."""
    return count_from_env(WORKERS_ENV, 0)


def pool(count: int, *, wait: bool) -> WorkerPool | None:
    """The process's pool of `count` workers, pinned one per usable core (cycled), started
    now where there is none (a pool of another size is closed first). With `wait`, waits
    for its start (None if it does not start within 300 s); else None until it has started.
    A pool started under other JAX settings (x64, the compile cache) or program store, or
    with a worker gone, is closed and started afresh."""
    with _lock:
        current = _state["pool"]
        if current is not None and not _fits(current, count):
            current.close()
            current = None
        if current is None:
            cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
            current = _state["pool"] = WorkerPool(count, cores)
    return current if current.ready(300.0 if wait else 0.0) else None


def _fits(worker_pool: WorkerPool, count: int) -> bool:
    # The pool serves a call only with its size, all its workers, and the caller's settings
    # as they were when it started (x64 changed since would cast the anchors in a worker).
    alive = all(worker.alive() for worker in worker_pool.workers)
    return worker_pool.count == count and alive and worker_pool.settings == _settings()


def running(count: int) -> WorkerPool | None:
    """The process's pool if it has `count` workers, all started, with this process's
    settings; else None (starts nothing)."""
    current = _state["pool"]
    if current is None or not _fits(current, count) or not current.ready(0.0):
        return None
    return current


def tracked(seconds: float) -> bool:
    """Adds `seconds` of a warm call the workers could have served; returns whether the
    process has now tracked `AFTER_SECONDS` in all (time to start them)."""
    with _lock:
        _state["tracked"] += seconds
        return _state["tracked"] >= AFTER_SECONDS


def close_workers() -> None:
    """Ends this process's worker processes (`track_batch`'s `workers`), if any: each
    exits once its current share is done, and is killed if it has not within 5 s. A later
    call that uses workers starts them again."""
    with _lock:
        current, _state["pool"] = _state["pool"], None
    if current is not None:
        current.close()


def _at_exit() -> None:
    # The process is ending: no worker holds anything to keep, so each is killed, not
    # waited for to finish its share.
    current = _state["pool"]
    if current is not None:
        current.close(kill=True)


atexit.register(_at_exit)
