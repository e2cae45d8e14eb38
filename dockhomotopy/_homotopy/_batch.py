"""`track_batch`: many anchors at once, without letting stragglers set the batch's cost.

Under `vmap` a `while_loop` runs until its slowest lane ends. So the batch is tracked in a
pool of `width` slots: each round advances every slot by at most `chunk` steps, then each slot
whose path has ended takes the next waiting anchor. A few long paths then cost about their own
length times the pool width, not times the whole batch. When the queue is empty and only
stragglers are left, they move to a pool eight times narrower, of at least 8 lanes (every
vectorised program runs a multiple of 8 lanes: see `_lanes.py`), called from the host (under
`jit` or `grad` the batch runs in one compiled pool instead).

Over several devices (`jax.devices()`: GPUs, or host devices, one per core, with
`jax.config.update("jax_num_cpu_devices", K)` before JAX starts) the anchors are split
evenly and each device runs its own shrinking pools on its share, from one host thread per
device; under `jit` or `grad` the split is a `jax.shard_map` of single pools instead. With
`threads=K`, each device's share is split again, into K shares tracked at once from K host
threads (on one CPU device: K cores, with the programs of a single thread).
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from .._sequential import LANE_CHOICES, map_lanes
from . import _iterate, _stored, _workers
from ._fresh import fresh as fresh_map
from ._implicit import stop_gradient_arrays
from ._iterate import AbstractTracker
from ._lanes import BLOCK, on_blocks, pad_lanes, padded
from ._linalg import AbstractLinearSolver
from ._maps import AbstractHomotopy
from ._memory import available_bytes, check_fits, default_max_lanes
from ._options import INT32_MAX, count_from_env
from ._results import TrackResult
from ._stored import stored_jit
from ._track import as_solver, prepare


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def _put(tree, idx, sub):
    return jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y), tree, sub)


def start(solver: AbstractTracker, homotopy: AbstractHomotopy, anchors: Array, args: Any):
    """The initial state of every lane."""
    return on_blocks(lambda a: _iterate.start(solver, homotopy, a, args), anchors)


def stopped(solver: AbstractTracker, homotopy, anchors, args, states):
    """Which lanes' loops have stopped (`terminate`), one flag per lane."""
    return jax.vmap(lambda a, st: solver.terminate(homotopy, a, args, st)[0])(anchors, states)


def advance(
    solver,
    homotopy,
    anchors,
    args,
    states,
    queue,
    count,
    width,
    chunk,
    stop_below,
    pool=None,
    rounds=None,
):
    """Tracks the lanes `queue[:count]` in a pool of `width` slots.

    Lanes outside `queue[:count]` must have ended already (the queue is padded with such
    lanes). Returns once every queued lane has ended or, when `stop_below > 0`, once the
    queue is empty and at most `stop_below` lanes are still running: those are left for a
    narrower pool, so that a few stragglers do not keep `width` slots busy.

    The slots advance side by side under `vmap`, or one after another where
    `pool_lanes(solver, homotopy)` is "sequential".

    `pool`, `(slots, next)`, goes on with a pool that an earlier call paused (default a
    new pool); `rounds` (an integer array) pauses this one after that many refills, so
    that the host gets control back: what a paused and resumed pool computes is what one
    call computes.

    **Returns:** `(states, pool, more)`, `more` True where the pool was paused with work
    left.
    """
    hom, args_nd = stop_gradient_arrays(homotopy), stop_gradient_arrays(args)
    sequential = pool_lanes(solver, homotopy) == "sequential"

    def run_chunk(state, a):
        return _iterate.advance(solver, hom, a, args_nd, state, steps=chunk)

    def more(carry):
        states, slots, nxt, _ = carry
        lanes = queue[slots]
        running = ~stopped(solver, hom, anchors[lanes], args_nd, _take(states, lanes))
        active = jnp.sum(running)
        drained = (nxt >= count) & (active <= stop_below)
        return ((active > 0) | (nxt < count)) & ~drained

    def pool_cond(carry):
        return more(carry) if rounds is None else more(carry) & (carry[3] < rounds)

    def pool_body(carry):
        states, slots, nxt, k = carry
        lanes = queue[slots]
        if sequential:  # each slot's steps alone: a stopped slot costs nothing
            sub = map_lanes(lambda x: run_chunk(*x), (_take(states, lanes), anchors[lanes]))
        else:
            sub = jax.vmap(run_chunk)(_take(states, lanes), anchors[lanes])
        states = _put(states, lanes, sub)
        ended = stopped(solver, hom, anchors[lanes], args_nd, sub)
        position = nxt + jnp.cumsum(ended) - 1
        refill = ended & (position < count)
        slots = jnp.where(refill, position, slots)
        return states, slots, nxt + jnp.sum(refill), k + 1

    if pool is None:
        pool = new_pool(width)
    carry = (states, *pool, jnp.zeros((), jnp.int32))
    carry = jax.lax.while_loop(pool_cond, pool_body, carry)
    return carry[0], carry[1:3], more(carry)


def pool_lanes(solver, homotopy) -> str:
    """How a pool advances its slots: "vectorised" (side by side, under `vmap`) or
    "sequential" (one after another, each with its own steps: `_sequential.map_lanes`).
    The tracker's `lanes` option where it has one and it is not "auto"; else what the map
    asks for (`AbstractHomotopy.tracking_lanes`)."""
    lanes = getattr(solver, "lanes", "auto")
    if lanes == "auto":
        lanes = homotopy.tracking_lanes
    if lanes not in LANE_CHOICES[1:]:
        raise ValueError(
            f"a map's `tracking_lanes` must be 'vectorised' or 'sequential', got {lanes!r}"
        )
    return lanes


def new_pool(width: int):
    """`(slots, next)` of a pool of `width` slots before its first round, as NumPy arrays:
    from the host they travel with the call that takes them (no eager conversion, one
    dispatch each); under a trace they are constants."""
    slots = np.arange(width, dtype=jax.dtypes.canonicalize_dtype(np.int64))
    return slots, np.asarray(width, slots.dtype)


def _land(solver, hom, anchors, args, states):
    # Every lane's end game, `BLOCK` lanes at a time (as the start and the verification),
    # through one call of `land_round` (so it is compiled once): first tries, then the
    # second try of each lane whose first did not land. The failed lanes (usually few or
    # none) are gathered, so a second try costs its own lanes only. A block short of lanes
    # repeats the first one still to do: it is landed and written back more than once,
    # identically.
    shape = solver.landing_shape(hom, anchors[0], args, _take(states, 0))
    if shape is None:
        return None
    num = anchors.shape[0]
    landings = jax.tree_util.tree_map(lambda x: jnp.zeros((num, *x.shape), x.dtype), shape)
    # 0: first try to play, 1: second try to play, 2: landed or tried twice.
    stage = jnp.zeros((num,), jnp.int32)

    def body(carry):
        landings, stage = carry
        todo = stage < 2
        lanes = jnp.nonzero(todo, size=BLOCK, fill_value=jnp.argmax(todo))[0]
        sub = _take(states, lanes)
        again = stage[lanes] == 1
        new = jax.vmap(lambda a, st, ld, ag: solver.land_round(hom, a, args, st, ld, ag))(
            anchors[lanes], sub, _take(landings, lanes), again
        )
        over = again | jax.vmap(solver.landed)(sub, new)
        return _put(landings, lanes, new), stage.at[lanes].set(jnp.where(over, 2, 1))

    landings, _ = jax.lax.while_loop(lambda c: jnp.any(c[1] < 2), body, (landings, stage))
    return landings


def finish(solver, homotopy, anchors, args, states) -> TrackResult:
    """The end game and results of every lane, with IFT derivatives."""
    hom, args_nd = stop_gradient_arrays(homotopy), stop_gradient_arrays(args)
    landings = _land(solver, hom, anchors, args_nd, states)
    # All lanes in one vmap, not in blocks: this is differentiated (by the implicit
    # function theorem), and it only gathers what the blocked end game computed.
    return jax.vmap(lambda a, st, ld: _iterate.finish(solver, homotopy, a, args, st, ld))(
        anchors, states, landings
    )


def run_pool(solver, homotopy, anchors, args, width: int, chunk: int) -> TrackResult:
    """The whole batch in one traceable pool (used under tracing and on each device)."""
    num = anchors.shape[0]
    anchors = pad_lanes(anchors, num)
    lanes = anchors.shape[0]
    states = start(solver, homotopy, anchors, args)
    queue = jnp.arange(lanes)
    states, _, _ = advance(
        solver, homotopy, anchors, args, states, queue, lanes, min(padded(width), lanes), chunk, 0
    )
    result = finish(solver, homotopy, anchors, args, states)
    return jax.tree_util.tree_map(lambda x: x[:num], result)


@stored_jit
def _advance_tier(
    solver, homotopy, anchors, args, states, queue, count, width, chunk, stop_below, pool, rounds
):
    # Part of one tier of `run_tiers`: `advance` for at most `rounds` rounds, and which
    # lanes have ended (for the next tier).
    states, pool, more = advance(
        solver, homotopy, anchors, args, states, queue, count, width, chunk, stop_below, pool,
        rounds,
    )  # fmt: skip
    return states, pool, more, stopped(solver, homotopy, anchors, args, states)


# `run_tiers` returns to the host about this often (seconds), so that Ctrl-C (or another
# device's thread stopping) takes effect: a compiled call cannot be interrupted. Its first
# call runs `_FIRST_ROUNDS` rounds (about 0.2 s of Example 1, all of a 1024-anchor batch's
# first tier), then the number of rounds follows the time they took.
_CALL_SECONDS = 0.25
_FIRST_ROUNDS = 256


class Stopped(Exception):
    """A batch stopped because another part of it was interrupted."""


_start_jit = stored_jit(start)
_finish_jit = stored_jit(finish)
_run_pool_jit = eqx.filter_jit(run_pool)

# Each tier of the pool is this many times narrower than the one before, and the narrowest
# has this many slots: each tier is one more program to compile.
_TIER_RATIO = 8
_NARROWEST = 16


def run_tiers(
    solver, homotopy, anchors, args, width: int, chunk: int, stop=None, report=None
) -> TrackResult:
    """The batch in pools of shrinking width: when only stragglers are left in a pool, they
    move to one `_TIER_RATIO` times narrower (compiled once per width, when first needed).

    Control comes back to the host about every `_CALL_SECONDS`; then a pending Ctrl-C is
    raised, `Stopped` is raised once `stop` (a `threading.Event`) is set, and
    `report(finished)` is called with how many of the anchors' paths have ended."""
    # Every pool, and the start and end of the batch, runs a multiple of LANES lanes: the
    # anchors are padded with copies of the last, and the pools' widths rounded up.
    num = anchors.shape[0]
    anchors = pad_lanes(anchors, num)
    states = _start_jit(solver, homotopy, anchors, args)
    _finish_jit.prefetch(solver, homotopy, anchors, args, states)  # while the pools run
    queue, count = np.arange(anchors.shape[0]), anchors.shape[0]
    width = min(padded(width), count)
    rounds = _FIRST_ROUNDS
    while True:
        narrower = padded(width // _TIER_RATIO)
        narrower = narrower if _NARROWEST <= narrower < width else 0
        pool, more = new_pool(width), True  # host inputs, as the queue and counts below
        while more:
            started = time.perf_counter()
            states, pool, more, ended = _advance_tier(
                solver,
                homotopy,
                anchors,
                args,
                states,
                queue,
                np.asarray(count, np.int32),
                width,
                chunk,
                narrower,
                pool,
                np.asarray(rounds, np.int32),
            )
            more = bool(more)
            if stop is not None and stop.is_set():
                raise Stopped()
            if report is not None:  # on the host, between compiled calls: no callback
                report(int(np.count_nonzero(np.asarray(ended)[:num])))
            factor = _CALL_SECONDS / max(time.perf_counter() - started, 1e-3)
            rounds = int(min(max(rounds * min(max(factor, 0.25), 4.0), 1), 2**30))
        ended = np.asarray(ended)
        running = np.flatnonzero(~ended)
        if running.size == 0:
            break
        queue = np.concatenate([running, np.flatnonzero(ended)])
        count, width = int(running.size), narrower
    result = _finish_jit(solver, homotopy, anchors, args, states)
    if anchors.shape[0] == num:  # no padding: each slice would dispatch a program
        return result
    return jax.tree_util.tree_map(lambda x: x[:num], result)


@eqx.filter_jit
def _run_sharded(solver, homotopy, anchors, args, width, chunk, mesh):
    spec = jax.sharding.PartitionSpec("lanes")
    replicated = jax.sharding.PartitionSpec()
    dynamic, static = eqx.partition((homotopy, args), eqx.is_array)

    def local(anchors, dynamic):
        homotopy, args = eqx.combine(dynamic, static)
        return run_pool(solver, homotopy, anchors, args, width, chunk)

    return jax.shard_map(
        local, mesh=mesh, in_specs=(spec, replicated), out_specs=spec, check_vma=False
    )(anchors, dynamic)


def _sharded(solver, homotopy, anchors, args, width, chunk, devices):
    # Under tracing: one pool per device, in one program.
    num = anchors.shape[0]
    pad = (-num) % len(devices)
    padded = jnp.concatenate([anchors, jnp.repeat(anchors[-1:], pad, axis=0)])
    mesh = jax.make_mesh(
        (len(devices),), ("lanes",), axis_types=(jax.sharding.AxisType.Auto,), devices=devices
    )
    lanes = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("lanes"))
    everywhere = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    dynamic, static = eqx.partition((homotopy, args), eqx.is_array)
    dynamic = jax.device_put(dynamic, everywhere)
    homotopy, args = eqx.combine(dynamic, static)
    out = _run_sharded(solver, homotopy, jax.device_put(padded, lanes), args, width, chunk, mesh)
    return jax.tree_util.tree_map(lambda x: x[:num], out)


def _concurrent(solver, homotopy, anchors, args, width, chunk, slots, report=None, verify=None):
    # Concrete inputs: each slot tracks a contiguous share in its own shrinking pools,
    # driven from its own host thread (JAX releases the GIL while a program runs). A slot
    # is a device the share is placed on, or None: the default device, with the inputs as
    # they are, so that the share runs the programs a single thread would.
    shares = _shares(anchors.shape[0], len(slots))
    host_anchors = np.asarray(anchors)
    dynamic, static = eqx.partition((homotopy, args), eqx.is_array)

    stop = threading.Event()
    finished, lock = [0] * len(shares), threading.Lock()

    def share_report(i):
        if report is None:
            return None

        def tell(count):
            with lock:  # each thread reports its share; the sum is the batch's
                finished[i] = count
                report(sum(finished))

        return tell

    def run(i):
        device = slots[i]
        if device is None:
            share = jax.device_put(host_anchors[shares[i]])  # a copy: no program
            out = run_tiers(solver, homotopy, share, args, width, chunk, stop, share_report(i))
            # Each share's own check, in its thread (in blocks of lanes, as the whole's).
            return out if verify is None else verify(out, share)
        with jax.default_device(device):  # thread-local: the pools' own arrays live here
            share = jax.device_put(host_anchors[shares[i]], device)
            hom, args_i = eqx.combine(jax.device_put(dynamic, device), static)
            return run_tiers(solver, hom, share, args_i, width, chunk, stop, share_report(i))

    pool = ThreadPoolExecutor(len(shares))
    try:
        futures = [pool.submit(run, i) for i in range(len(shares))]
        parts = [f.result() for f in futures]
    except BaseException:
        # Ctrl-C reaches this thread only; the others stop at their next return to the
        # host instead of tracking their whole share first.
        stop.set()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return _join(parts, slots[0])


def _shares(num: int, count: int) -> list[slice]:
    # The even, contiguous shares of `num` anchors that threads and workers track, cut on
    # the host (no program of their own to compile); empty ones left out.
    sizes = [len(i) for i in np.array_split(np.arange(num), count)]
    bounds = np.cumsum([0, *sizes])
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def _join(parts, device=None):
    # The shares' results, in order, on `device`. None (the default device, the shares'
    # own or NumPy): joined there by one program. Shares from several devices are joined
    # on the host and put on `device` in one call.
    if device is None:
        return _concatenate(parts)
    joined = jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)
    return jax.device_put(joined, device)


def _pool_size(name: str, value, low: int = 1, high: int = INT32_MAX) -> int:
    # NumPy integers are accepted (as Python ints: these are static sizes), bools are not.
    if isinstance(value, np.integer) and not isinstance(value, np.bool_):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"`{name}` must be an integer in [{low}, {high}], got {value!r}")
    return value


THREADS_ENV = "DOCKHOMOTOPY_THREADS"
"""`DOCKHOMOTOPY_THREADS=K` sets the threads of a call that names none (1: the opt-out)."""

# The fewest anchors per thread of the automatic choice: below it a second thread costs
# more than it brings (`benchmarks/README.md`, "Session 13").
MIN_SHARE = 256


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _threads_env() -> int | None:
    return count_from_env(THREADS_ENV, 1)


def auto_threads(solver, fresh_map, devices, num: int, n1: int) -> int:
    """The threads `track_batch` uses where none are named: one per usable core, on a
    single CPU device, with at least `MIN_SHARE` anchors each, and only where neither the
    linear solver nor the map (`_fresh.FreshMap.uses_lapack`) calls LAPACK; else 1. Several
    devices (or a GPU) get one thread each."""
    if len(devices) != 1 or devices[0].platform != "cpu" or fresh_map is None:
        return 1
    threads = min(usable_cores(), num // MIN_SHARE)
    if threads < 2:
        return 1
    linear_solver = getattr(solver, "linear_solver", None)
    if not isinstance(linear_solver, AbstractLinearSolver) or linear_solver.uses_lapack(n1):
        return 1
    return 1 if fresh_map.uses_lapack() else threads


def _check_devices(solver, n1, devices, threads):
    linear_solver = getattr(solver, "linear_solver", None)
    if not isinstance(linear_solver, AbstractLinearSolver):
        return
    if len(devices) * threads > 1 and any(d.platform == "cpu" for d in devices):
        if linear_solver.uses_lapack(n1):
            over = f"{len(devices)} CPU devices" if len(devices) > 1 else f"{threads} threads"
            raise ValueError(
                f"track_batch over {over} needs a linear solver without "
                f"LAPACK calls, NormalFlow(linear_solver=GaussJordan()) (the old 'gauss'); got "
                f"{linear_solver!r} (-> {linear_solver.resolve(n1)!r} for {n1 - 1} unknowns): "
                "jaxlib's LAPACK kernels can deadlock when several host threads run at once."
            )


def track_batch(
    fn: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]] | None,
    anchors: Float[ArrayLike, "N n"],
    args: PyTree = None,
    solver: AbstractTracker | None = None,
    options: dict | None = None,
    *,
    homotopy: AbstractHomotopy | None = None,
    width: int = 64,
    chunk: int = 8,
    devices=None,
    fresh: bool = True,
    max_lanes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    threads: int | None = None,
    workers: int | None = None,
) -> TrackResult:
    """`track` from each of N anchors; the fields of the result gain a leading axis N.

    Every path gets its own `result` code: a failing path (non-finite map, a curve running
    off to infinity, ...) never stops the others, and a batch never raises for one (there
    is no `throw`).

    **Arguments:**

    - `fn`, `args`, `solver`, `options`, `homotopy`, `fresh`: as for `track` (the map is
        traced afresh once per call, and every path is verified with that trace).
    - `anchors`: `Float[Array, "N n"]`, one anchor per row.
    - `width`: how many paths advance side by side (lanes of the vectorised step),
        rounded up to a multiple of 8: every vectorised program runs a multiple of 8
        lanes, a lone `track` too, so that an anchor's path, code and root are the same
        (bitwise, on one device) whatever batch it is in, in whatever order.
    - `chunk`: steps each lane takes between refills of finished lanes.
    - `devices`: the devices to spread the batch over; default `jax.devices()`. One
        device other than `jax.devices()[0]` tracks the batch there. With more
        than one, the anchors are split evenly and each device tracks its share (on
        CPU devices the linear solver must then make no LAPACK call: `GaussJordan()`,
        which `AutoLinearSolver()` is up to 24 unknowns).
    - `threads`: host threads per device, each tracking an even share of the device's
        anchors in its own pools, at the same time: on one CPU device, `threads=K` uses K
        cores with the programs one thread compiles (host devices compile every program
        once per device), and each anchor gets the answer it gets alone, bitwise. As with
        several devices, on a CPU the linear solver must then make no LAPACK call, and so
        should the map. Default (None): `$DOCKHOMOTOPY_THREADS` if set, else
        `auto_threads`: on a single CPU device, one thread per core this process may use,
        with at least 256 anchors each, where neither the linear solver nor the map's
        trace calls LAPACK; else 1. `threads=1` (or `DOCKHOMOTOPY_THREADS=1`) keeps the
        batch on the calling thread. Not used under `jit` or `grad`.
    - `workers`: worker processes (`_workers.py`), each pinned to one core before JAX
        starts in it, each tracking an even share with the programs a single thread
        runs: a pinned core's speed on every core, LAPACK calls included. `workers=K`
        starts K (once per process; the first call waits for them), and 0 uses none.
        Default (None): `$DOCKHOMOTOPY_WORKERS` if set, else automatic: on a single CPU
        device with two usable cores or more, where the OS lets a process pin itself
        (Linux), where no `threads` or `devices` are named and every share has at least
        32 anchors, once this process has spent 2 s in all in warm calls on such batches
        (calls that compiled nothing), one worker per core starts in the background
        (where 1 GiB per worker is available: each holds its own JAX and programs), and
        each call after they have started uses them. A map that cannot be pickled (a
        lambda, a closure) is tracked in this process. A map made only of this package's
        and the JAX libraries' code (a `DockingProblem`'s residual) is verified in the
        workers, each its own share, by the trace that every process makes of it alike;
        any other map is verified here, by this call's trace. Not used under `jit` or
        `grad`.
    - `max_lanes`: the most anchors tracked at once; a larger batch is tracked in
        consecutive parts of this size, with the same result lane for lane, so that its
        memory stays bounded (most of a lane's memory is the end game's Jacobians).
        Default: 65536, or fewer to stay within a quarter of the available memory.
    - `progress`: called as `progress(finished, N)` with how many paths have ended, from
        Python between the tracker's compiled calls (about every quarter of a second; the
        first call comes once the first compiled call, compile included, returns). It
        changes no result. Not called under `jit` or `grad`, where the batch is one
        compiled program.

    **Returns:**

    A `TrackResult` whose fields have a leading axis N, in the order of `anchors`.

    Raises a one-line `ValueError`, before any work, for a batch whose results alone
    would not fit in memory.
    """
    if not isinstance(fresh, bool):
        raise ValueError(f"`fresh` must be True or False, got {fresh!r}")
    width, chunk = _pool_size("width", width), _pool_size("chunk", chunk)
    if max_lanes is not None:
        max_lanes = _pool_size("max_lanes", max_lanes)
    threads = _threads_env() if threads is None else _pool_size("threads", threads)
    named = threads is not None  # else chosen below, once the map is traced
    workers = _workers.workers_env() if workers is None else _pool_size("workers", workers, 0, 1024)
    if progress is not None and not callable(progress):
        raise ValueError(f"`progress` must be a function or None, got {progress!r}")
    solver = as_solver(solver, options)
    shape = np.shape(anchors)
    if len(shape) == 2 and not isinstance(anchors, jax.core.Tracer):
        # Before the anchors are converted (a copy): what cannot fit is refused first.
        check_fits(shape[0], shape[1], solver.record, what="track_batch")
    hom, anchors = prepare(fn, anchors, args, solver, homotopy, 2, "anchors")
    pool_lanes(solver, hom)  # a map's bad `tracking_lanes` is refused before any work
    given_devices = devices
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("`devices` must name at least one device (None: all of them)")
    _check_devices(solver, anchors.shape[1] + 1, devices, threads if named else 1)
    if workers and (named or len(devices) != 1 or devices[0].platform != "cpu"):
        raise ValueError(
            "track_batch: `workers` are for one CPU device and no `threads`; got "
            f"workers={workers}, threads={threads}, devices={list(devices)}"
        )
    traced = any(
        isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((anchors, args, hom))
    )
    now = fresh_map(hom, anchors.shape[1], args) if fresh else None
    if not named:
        num_anchors, n1 = anchors.shape[0], anchors.shape[1] + 1
        threads = 1 if traced else auto_threads(solver, now, devices, num_anchors, n1)
    pinned = now.pin(hom) if fresh else hom
    # Under jit or grad the host cannot look at the lanes between pools: single pools.
    if traced:
        if len(devices) <= 1:
            result = _run_pool_jit(solver, pinned, anchors, args, width, chunk)
        else:
            result = _sharded(solver, pinned, anchors, args, width, chunk, devices)
        return now.verify(result, anchors, solver.residual_tol) if fresh else result
    num, n = anchors.shape
    lanes = default_max_lanes(n, solver.record) if max_lanes is None else max_lanes
    # One host thread per slot: a device, `threads` times over; None for the default device
    # alone, whose inputs stay as they are (the programs of a single thread).
    alone = len(devices) == 1 and devices[0] == jax.devices()[0]
    slots = [None if alone else device for device in devices for _ in range(threads)]
    # Worker processes: named, or automatic once the process has tracked long enough.
    auto = workers is None and not named and given_devices is None and alone
    auto = auto and devices[0].platform == "cpu" and usable_cores() >= 2
    auto = auto and num >= 2 * _workers.MIN_WORKER_SHARE and _workers.CAN_PIN
    procs = workers or (usable_cores() if auto else 0)
    # The pool that tracks this call, and what its workers are sent (`common`: None for a
    # map that cannot be pickled, which is tracked here and starts no worker).
    pool, common = None, None
    if workers:
        common = _workers.payload(solver, pinned, args)
        pool = None if common is None else _workers.pool(workers, wait=True)
        if common is not None and pool is None:
            warnings.warn(
                f"track_batch: the {workers} worker processes did not start; tracking here",
                RuntimeWarning,
                stacklevel=2,
            )
    elif auto:
        pool = _workers.running(procs)
        common = None if pool is None else _workers.payload(solver, pinned, args)

    def part(anchors, before):
        # `before`: the paths of the earlier parts, all ended.
        tell = None if progress is None else (lambda count: progress(before + count, num))

        def verify(result, anchors):
            return now.verify(result, anchors, solver.residual_tol) if fresh else result

        shares = None
        # A map whose trace every process makes alike is verified in the workers, each its
        # own share, as threads do; any other map here, by this call's trace.
        check = solver.residual_tol if fresh and now.shared else None
        if pool is not None and common is not None:
            shares = _in_workers(
                pool, common, solver, pinned, anchors, args, width, chunk, tell, check, verify
            )
        if shares is not None:
            return shares if check is not None else verify(shares, anchors)
        if slots == [None]:
            return verify(
                run_tiers(solver, pinned, anchors, args, width, chunk, report=tell), anchors
            )
        if all(slot is None for slot in slots):  # threads on the default device
            return _concurrent(solver, pinned, anchors, args, width, chunk, slots, tell, verify)
        return verify(
            _concurrent(solver, pinned, anchors, args, width, chunk, slots, tell), anchors
        )

    started, compiled = time.perf_counter(), _stored.compiled()
    parts = [part(anchors[i : i + lanes], i) for i in range(0, num, lanes)]
    warm = _stored.compiled() == compiled
    if auto and pool is None and warm and _workers.tracked(time.perf_counter() - started):
        # Enough warm time the workers could have saved: they start, for calls to come,
        # where they can be sent the map and have the memory they need.
        roomy = available_bytes() >= procs * _workers.WORKER_BYTES
        if roomy and _workers.payload(solver, pinned, args) is not None:
            _workers.pool(procs, wait=False)
    return parts[0] if len(parts) == 1 else _concatenate(parts)


def _in_workers(pool, common, solver, homotopy, anchors, args, width, chunk, report, check, verify):
    # One share per worker, the threads' shares (`_shares`); a share whose worker failed
    # is tracked here, with a one-line warning (and verified here, by `verify`, where the
    # workers verify theirs: `check`). None: the pool is busy with another thread's batch.
    host_anchors = np.asarray(anchors)
    shares = [host_anchors[share] for share in _shares(anchors.shape[0], pool.count)]
    outcomes = pool.track(common, shares, width, chunk, report, check)
    if outcomes is None:  # another thread's batch is in the workers: this one stays here
        return None
    for i, outcome in enumerate(outcomes):
        if isinstance(outcome, _workers.WorkerFailed):
            warnings.warn(
                f"track_batch: a worker failed ({outcome}); its share is tracked here",
                RuntimeWarning,
                stacklevel=3,
            )
            share = jax.device_put(shares[i])
            outcomes[i] = run_tiers(solver, homotopy, share, args, width, chunk)
            if check is not None:
                outcomes[i] = verify(outcomes[i], share)
    return _join(outcomes)


@stored_jit
def _concatenate(parts):
    # Results of consecutive parts (a list), joined field by field in one program: one
    # call, where a concatenation per field would dispatch one each (38 for a result).
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)
