"""`track_batch`: many anchors at once, without letting stragglers set the batch's cost.

Under `vmap` a `while_loop` runs until its slowest lane ends. So the batch is tracked in a
pool of `width` slots: each round advances every slot by at most `chunk` steps, then each slot
whose path has ended takes the next waiting anchor. A few long paths then cost about their own
length times the pool width, not times the whole batch. All of it is one compiled loop.

Over several devices (`jax.devices()`: GPUs, or host devices with
`XLA_FLAGS=--xla_force_host_platform_device_count=K`) the anchors are split evenly with
`jax.shard_map`, and each device runs its own pool on its share.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, PyTree

from ._implicit import stop_gradient_arrays
from ._maps import AbstractHomotopy
from ._normal_flow import NormalFlow
from ._results import TrackResult
from ._track import (
    as_anchors,
    as_homotopy,
    as_solver,
    check_map,
    check_options,
    with_implicit_derivative,
)


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def _put(tree, idx, sub):
    return jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y), tree, sub)


def run_pool(
    solver: NormalFlow,
    homotopy: AbstractHomotopy,
    anchors: Array,
    args: Any,
    width: int,
    chunk: int,
) -> TrackResult:
    """The pooled loop over an (N, n) batch (traceable; `width` and `chunk` are static)."""
    num = anchors.shape[0]
    width = min(width, num)
    hom = stop_gradient_arrays(homotopy)
    args_nd = stop_gradient_arrays(args)
    states = jax.vmap(lambda a: solver.init(hom, a, args_nd))(anchors)

    def advance(state, a):
        def cond(carry):
            st, k = carry
            return ~solver.terminate(st) & (k < chunk)

        def body(carry):
            st, k = carry
            return solver.step(hom, a, args_nd, st), k + 1

        return jax.lax.while_loop(cond, body, (state, jnp.zeros((), jnp.int32)))[0]

    def pool_cond(carry):
        states, slots, nxt = carry
        ended = jax.vmap(solver.terminate)(_take(states, slots))
        return ~jnp.all(ended) | (nxt < num)

    def pool_body(carry):
        states, slots, nxt = carry
        sub = jax.vmap(advance)(_take(states, slots), anchors[slots])
        states = _put(states, slots, sub)
        ended = jax.vmap(solver.terminate)(sub)
        queue = nxt + jnp.cumsum(ended) - 1
        refill = ended & (queue < num)
        slots = jnp.where(refill, queue, slots)
        return states, slots, nxt + jnp.sum(refill)

    slots = jnp.arange(width)
    carry = (states, slots, jnp.asarray(width, slots.dtype))
    states, _, _ = jax.lax.while_loop(pool_cond, pool_body, carry)
    results = jax.vmap(lambda a, st: solver.postprocess(hom, a, args_nd, st))(anchors, states)
    return jax.vmap(lambda r, a: with_implicit_derivative(r, homotopy, a, args))(results, anchors)


_run_pool_jit = eqx.filter_jit(run_pool)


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


def track_batch(
    fn: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]] | None,
    anchors: Float[ArrayLike, "N n"],
    args: PyTree = None,
    *,
    options: NormalFlow | dict | None = None,
    homotopy: AbstractHomotopy | None = None,
    width: int = 256,
    chunk: int = 8,
    devices=None,
) -> TrackResult:
    """`track` from each of N anchors; the fields of the result gain a leading axis N.

    Every path gets its own `result` code: a failing path (non-finite map, a curve running
    off to infinity, ...) never stops the others.

    **Arguments:**

    - `fn`, `args`, `options`, `homotopy`: as for `track`.
    - `anchors`: `Float[Array, "N n"]`, one anchor per row.
    - `width`: how many paths advance side by side (lanes of the vectorised step).
    - `chunk`: steps each lane takes between refills of finished lanes.
    - `devices`: the devices to spread the batch over; default `jax.devices()`. With more
        than one, the anchors are split evenly (padded with copies of the last anchor,
        whose results are dropped) and each device tracks its share.

    **Returns:**

    A `TrackResult` whose fields have a leading axis N, in the order of `anchors`.
    """
    solver = as_solver(options)
    check_options(solver)
    hom = as_homotopy(fn, homotopy)
    anchors = as_anchors(anchors, 2, "anchors")
    for name, value in (("width", width), ("chunk", chunk)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"`{name}` must be an integer >= 1, got {value!r}")
    check_map(hom, anchors[0], args)
    devices = tuple(jax.devices() if devices is None else devices)
    if len(devices) <= 1:
        return _run_pool_jit(solver, hom, anchors, args, width, chunk)
    return _sharded(solver, hom, anchors, args, width, chunk, devices)
