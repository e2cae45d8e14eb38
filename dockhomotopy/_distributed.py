"""`solve` and `sweep` on an executor: a local process pool, or a Dask cluster.

The work unit is (one parameter value's arguments, one chunk of its anchors). The host that
calls `solve` or `sweep` draws the anchors, sends the units out through any
`concurrent.futures.Executor`, and verifies and writes what comes back; a worker only tracks.
Every unit carries its program (the problem, map, units and tracker) pickled once, and a
worker keeps the unpickled program by its digest, so the same objects reach the tracker's
compiled functions unit after unit and nothing is traced or compiled twice in one worker
(where a persistent compile cache is on, a fresh worker loads from it instead).

Every vectorised program of the tracker runs a multiple of 8 lanes, and a batch of more
than `BLOCK` (64) anchors is started, landed and verified `BLOCK` lanes at a time in pools
of at most 64 (`_homotopy/_lanes.py`): so the units, concatenated, are the local batch lane
for lane, bitwise. A batch of more than 64 anchors goes out in units of a multiple of 64
anchors, each tracked on 64 lanes at least (the last filled up with copies of its last
anchor); a smaller batch in units of 16 lanes at least (see `_MIN_LANES`). The verification
runs here on the whole batch, as locally.

A unit whose worker died is sent again (at most `RETRIES` times): its future fails with
`BrokenExecutor` (a process pool) or it is rescheduled by the scheduler itself (Dask). Each
result is taken once, by its unit's key, so a unit is never counted twice.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import multiprocessing
import os
import pickle
import socket
import threading
import time
from collections.abc import Iterable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._homotopy._lanes import BLOCK, LANES, padded

UNIT_SIZE = 2048
"""Anchors per unit (one task) of `solve` and `sweep` on an executor."""
RETRIES = 3
"""How many times a unit whose worker died is sent again before the run stops."""
CONNECT_TIMEOUT = 10.0
"""Seconds `dask_client` waits for a scheduler."""

_DASK_MISSING = (
    "Dask is not installed: pip install 'dockhomotopy[distributed]' (or 'dask[distributed]')"
)


# ----------------------------------------------------------------------------- executors


def _pin(counter, cores) -> None:
    # A pool worker's initializer: one core each, in the order the workers start.
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cores[index % len(cores)]})
        except OSError:
            pass  # a core taken away meanwhile: unpinned is still correct


class ProcessPool(cf.Executor):
    """A `concurrent.futures.Executor` of local worker processes, each pinned to one core,
    for `solve(..., executor=)` and `sweep(..., executor=)` (the command's `--workers N`).

    Workers are started with the `spawn` method (a forked copy of a process that runs JAX
    can deadlock) and keep their compiled programs from unit to unit. Where a worker dies,
    the futures in flight fail with `BrokenProcessPool`, as in a `ProcessPoolExecutor`; the
    next `submit` starts a fresh pool, so a sweep sends those units again and goes on.

    **Arguments:**

    - `workers`: how many processes; default one per core this process may run on
        (`os.sched_getaffinity`).
    - `pin`: pin worker `i` to the `i`-th of those cores (modulo their number).

    Raises a one-line `ValueError` for a `workers` that is not an integer >= 1.
    """

    def __init__(self, workers: int | None = None, *, pin: bool = True):
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        if workers is None:
            workers = len(cores) or os.cpu_count() or 1
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self._workers = workers
        self._context = multiprocessing.get_context("spawn")
        self._initializer = None
        if pin and cores:
            self._initializer = (_pin, (self._context.Value("i", 0), cores))
        self._lock = threading.Lock()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._closed = False
        self.restarts = 0
        """How many times a pool was started again after a worker died."""

    @property
    def workers(self) -> int:
        """The number of worker processes."""
        return self._workers

    def _fresh(self) -> cf.ProcessPoolExecutor:
        initializer, initargs = self._initializer or (None, ())
        return cf.ProcessPoolExecutor(
            self._workers, mp_context=self._context, initializer=initializer, initargs=initargs
        )

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot schedule new futures after shutdown")
            if self._pool is None:
                self._pool = self._fresh()
            try:
                return self._pool.submit(fn, *args, **kwargs)
            except cf.BrokenExecutor:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._fresh()
                self.restarts += 1
                return self._pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=wait, cancel_futures=cancel_futures)

    def __exit__(self, kind, value, traceback):
        # After an error or Ctrl-C, do not wait for the units still running.
        self.shutdown(wait=kind is None, cancel_futures=kind is not None)
        return False


def dask_client(address: str, *, timeout: float = CONNECT_TIMEOUT):
    """A `dask.distributed.Client` connected to the scheduler at `address` (the command's
    `--scheduler`), to pass as `executor=` to `solve` or `sweep`; close it when done (it is
    a context manager).

    **Arguments:**

    - `address`: the scheduler's address, e.g. `tcp://10.0.0.5:8786` (what `dask
        scheduler` prints).
    - `timeout`: seconds to wait for the scheduler.

    **Returns:** the `Client`.

    Raises a one-line `ValueError` when Dask is not installed (`pip install
    'dockhomotopy[distributed]'`) or no scheduler answers at `address` within `timeout`.
    """
    try:
        import distributed
    except ImportError:
        raise ValueError(f"--scheduler {address}: {_DASK_MISSING}") from None
    try:
        return distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ValueError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s ({reason})"
        ) from None


def as_executor(executor) -> cf.Executor | None:
    """`executor` as a `concurrent.futures.Executor`: itself, or a Dask `Client`'s
    `get_executor()`; None stays None. Raises a one-line `TypeError` for anything else."""
    if executor is None or isinstance(executor, cf.Executor):
        return executor
    if type(executor).__module__.split(".")[0] == "distributed" and hasattr(
        executor, "get_executor"
    ):
        return executor.get_executor(pure=False)
    raise TypeError(
        "executor must be a concurrent.futures.Executor (dh.ProcessPool, ProcessPoolExecutor, "
        f"a Dask Client's get_executor()) or a dask.distributed.Client, got {type(executor)}"
    )


def _slots(executor: cf.Executor) -> int:
    # How many units can run at once: the pool's workers, or the Dask cluster's threads.
    if isinstance(executor, ProcessPool):
        return executor.workers
    if isinstance(executor, (cf.ProcessPoolExecutor, cf.ThreadPoolExecutor)):
        return executor._max_workers
    client = getattr(executor, "_client", None)
    if client is not None and hasattr(client, "nthreads"):
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:
            pass
    return os.cpu_count() or 1


# ----------------------------------------------------------------------------- worker side


@dataclasses.dataclass(frozen=True)
class Program:
    """What every unit of one `solve` or `sweep` tracks with (sent once per unit, pickled)."""

    problem: Any
    homotopy: Any
    scaling: Any
    bounds: Any
    solver: Any
    options: Any
    width: int

    def track(self, args, anchors) -> Any:
        """The tracked paths from `anchors` (in the tracker's units) at `args`, as local
        `solve` tracks them, end points in the problem's units."""
        from ._solve import _plan, _tracked

        plan = _plan(self.problem, args, self.homotopy, self.scaling, self.bounds)
        return _tracked(plan, jnp.asarray(anchors), self.solver, self.options, self.width, None)


@dataclasses.dataclass(frozen=True)
class _Unit:
    program: bytes  # a pickled Program, the same bytes for every unit of a run
    digest: str
    cache_dir: str | None  # the caller's compile cache (None: no cache)
    host: str
    key: tuple  # (job, first anchor)
    args: Any
    anchors: np.ndarray
    lanes: int  # the fewest lanes to track them on (copies of the last anchor fill up)
    attempt: int = 0


@dataclasses.dataclass(frozen=True)
class _Done:
    key: tuple
    track: Any  # a TrackResult of NumPy arrays
    worker: str
    seconds: float  # tracking time in the worker


_programs: dict[str, Program] = {}  # per worker process: the programs it has tracked with
_KEEP = 8


def _use_cache(unit: _Unit) -> None:
    # A worker on the caller's machine shares the caller's cache; another one uses its own
    # default place; none when the caller runs without one. The first unit decides.
    from . import _cache

    if unit.cache_dir is None:
        _cache.setup(enabled=False)
        return
    if unit.host == socket.gethostname():
        os.environ.setdefault(_cache.CACHE_DIR_ENV, unit.cache_dir)
    _cache.setup()


def run_unit(unit: _Unit) -> _Done:
    """Tracks one unit in a worker (the function every task runs)."""
    _use_cache(unit)
    program = _programs.get(unit.digest)
    if program is None:
        program = pickle.loads(unit.program)
        if len(_programs) >= _KEEP:
            _programs.pop(next(iter(_programs)))
        _programs[unit.digest] = program
    start = time.perf_counter()
    num = unit.anchors.shape[0]
    fill = np.repeat(unit.anchors[-1:], max(unit.lanes - num, 0), axis=0)
    anchors = np.concatenate([unit.anchors, fill])
    track = program.track(unit.args, anchors)
    track = jax.tree_util.tree_map(lambda x: np.asarray(x)[:num], track)
    seconds = time.perf_counter() - start
    return _Done(unit.key, track, f"{socket.gethostname()}:{os.getpid()}", seconds)


# ----------------------------------------------------------------------------- caller side


def _pickled(program: Program) -> bytes:
    try:
        import cloudpickle  # Dask's serialiser: also takes lambdas and local classes
    except ImportError:
        return pickle.dumps(program)
    return cloudpickle.dumps(program)


def _stride(unit_size: int) -> int:
    # Anchors per unit: a multiple of 8 lanes (no unit but the last pads lanes), 16 at least.
    if isinstance(unit_size, bool) or not isinstance(unit_size, int) or unit_size < 1:
        raise ValueError(f"unit_size must be an integer >= 1, got {unit_size!r}")
    return max(padded(unit_size), _MIN_LANES)


# XLA's CPU backend compiles the tracker's 8-lane programs to other code than those of
# 16 lanes or more, which rounds differently (measured on the 2-unknown test problem: one
# batch of 64 anchors, and the same in units of 16, 24 or 32, agree bitwise; in units of 8
# they do not). A batch of more than 8 anchors runs in pools of 16 lanes or more, so each of
# its units is tracked on 16 lanes at least; a batch of at most 8, as one unit, as it is.
_MIN_LANES = 2 * LANES


def _run(executor: cf.Executor, units: Iterator[_Unit], window: int) -> Iterator[_Done]:
    # Keeps `window` units in flight, sends again those whose worker died, and yields each
    # unit's result once, as it arrives.
    pending: dict[cf.Future, _Unit] = {}
    taken: set[tuple] = set()

    def send(unit):
        try:
            pending[executor.submit(run_unit, unit)] = unit
        except cf.BrokenExecutor as e:
            raise RuntimeError(
                f"the executor is broken ({e}); a ProcessPoolExecutor cannot run anything "
                "after a worker died: dh.ProcessPool starts a fresh pool instead"
            ) from None

    def top_up():
        while len(pending) < window:
            unit = next(units, None)
            if unit is None:
                return
            send(unit)

    try:
        top_up()
        while pending:
            done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for future in done:
                unit = pending.pop(future)
                try:
                    result = future.result()
                except (cf.BrokenExecutor, cf.CancelledError) as e:
                    if unit.attempt >= RETRIES:
                        raise RuntimeError(
                            f"a unit's worker died {unit.attempt + 1} times (anchors from "
                            f"{unit.key[1]} of job {unit.key[0]}): {e or type(e).__name__}"
                        ) from None
                    send(dataclasses.replace(unit, attempt=unit.attempt + 1))
                    continue
                except Exception as e:
                    if type(e).__name__ != "KilledWorker":
                        raise
                    # Dask gave up on it: the unit itself takes its workers down.
                    raise RuntimeError(
                        f"the unit of anchors from {unit.key[1]} of job {unit.key[0]} killed "
                        f"every worker that ran it ({str(e).splitlines()[0]})"
                    ) from None
                if result.key not in taken:
                    taken.add(result.key)
                    yield result
            top_up()
    finally:
        for future in pending:
            future.cancel()


def track_jobs(
    executor: cf.Executor,
    program: Program,
    jobs: Iterable[tuple[Any, Any, Any]],
    unit_size: int = UNIT_SIZE,
    log: list | None = None,
) -> Iterator[tuple[Any, Any]]:
    """Tracks each job `(name, args, anchors)` on `executor` in units of `unit_size`
    anchors, and yields `(name, TrackResult)` for each job once all its units are in (in
    the order they finish). Jobs are taken from `jobs` only as units are sent. `log`, if
    given, gets `(job, first anchor, anchors, worker, seconds tracking)` per unit."""
    from ._cache import setup as cache_setup

    stride = _stride(unit_size)  # checked before any work
    cache_dir = cache_setup()
    blob = _pickled(program)
    digest = hashlib.sha256(blob).hexdigest()[:16]
    host = socket.gethostname()
    expected: dict[int, int] = {}
    names: dict[int, Any] = {}
    parts: dict[int, dict[int, Any]] = {}

    def units():
        for job, (name, args, anchors) in enumerate(jobs):
            anchors = np.asarray(anchors)
            args = jax.tree_util.tree_map(np.asarray, args)
            num = anchors.shape[0]
            if num > BLOCK:
                # Locally such a batch runs in pools and blocks of BLOCK lanes: so does each
                # unit (a multiple of BLOCK anchors, the last one filled up to BLOCK).
                starts = range(0, num, -(-stride // BLOCK) * BLOCK)
                lanes = BLOCK
            else:
                starts = range(0, num, stride)
                lanes = min(padded(num), _MIN_LANES)
            expected[job], names[job], parts[job] = len(starts), name, {}
            for s in starts:
                yield _Unit(
                    blob,
                    digest,
                    None if cache_dir is None else str(cache_dir),
                    host,
                    (job, s),
                    args,
                    anchors[s : s + starts.step],
                    lanes,
                )

    window = 2 * _slots(executor) + 2
    for done in _run(executor, units(), window):
        job, start = done.key
        parts[job][start] = done.track
        if log is not None:
            log.append((job, start, done.track.value.shape[0], done.worker, done.seconds))
        if len(parts[job]) == expected[job]:
            done_parts = parts.pop(job)
            pieces = [done_parts[s] for s in sorted(done_parts)]
            whole = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.concatenate(xs)), *pieces)
            yield names.pop(job), whole


def track_on(executor: cf.Executor, program: Program, args, anchors, unit_size: int = UNIT_SIZE):
    """The `TrackResult` of `anchors` (`Float[Array, "N n"]`, the tracker's units) tracked
    on `executor` in units of `unit_size` anchors: lane for lane the local one."""
    ((_, whole),) = track_jobs(executor, program, [(None, args, anchors)], unit_size)
    return whole
