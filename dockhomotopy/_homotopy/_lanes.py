"""Lanes: every vectorised program of the tracker computes each anchor the same way,
whatever the batch it is in."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Every vectorised program of the tracker runs a multiple of this many lanes (copies of
# the last lane fill the rest), a lone `track` too: XLA's CPU backend compiles a lane
# count that is not a multiple of the vector width to other code, which rounds
# differently. Measured on Example 1 (this project's AVX-512 CPU): pools of 4, 8, 12, 16
# and 64 lanes gave every root bitwise the same, pools of 1-3, 5-7, 9 and 10 lanes roots
# up to 9e-16 apart, and on the rare path near a decision (the step budget, a rejected
# step) another code. 8 is AVX-512's width for float64, a multiple of AVX2's 4.
LANES = 8


def padded(num: int) -> int:
    """The smallest multiple of `LANES` that is at least `num`."""
    return -(-num // LANES) * LANES


def pad_lanes(tree, num: int):
    """`tree` (a leading lane axis of length `num` on every leaf) padded to `padded(num)`
    lanes with copies of its last lane. A NumPy leaf is padded with NumPy, on the host (no
    eager program to fetch); any other with jax.numpy."""
    extra = padded(num) - num
    if extra == 0:
        return tree

    def pad(x):
        xp = np if isinstance(x, np.ndarray) else jnp
        return xp.concatenate([x, xp.repeat(x[-1:], extra, axis=0)])

    return jax.tree_util.tree_map(pad, tree)


def on_lanes(fn, *xs):
    """`jax.vmap(fn)(*xs)`, computed on a multiple of `LANES` lanes (see `LANES`)."""
    num = jax.tree_util.tree_leaves(xs)[0].shape[0]
    out = jax.vmap(fn)(*pad_lanes(xs, num))
    return jax.tree_util.tree_map(lambda x: x[:num], out)


@jax.custom_batching.custom_vmap
def any_lane(flag):
    """`flag` (a bool scalar) outside `vmap`; under `vmap`, whether any lane's `flag` is
    True, as one value shared by every lane.

    As the predicate of a `lax.cond` under `vmap`, it keeps the cond a branch taken at run
    time (a per-lane predicate makes it a select of both branches, each computed every
    time): a branch that no lane needs is skipped. Every lane then gets the branch that
    some lane needed, so that branch must leave each lane that does not need it with the
    same result as the other branch would.
    """
    return flag


@any_lane.def_vmap
def _any_lane_vmap(axis_size, in_batched, flag):
    del axis_size
    (batched,) = in_batched
    return (jnp.any(flag) if batched else flag), False


# The lanes of a whole batch (its start, its end game, its results) are computed this many
# at a time, whatever the batch's size: XLA's CPU backend also compiles a large lane count
# to other code than a small one (on Example 1, starting 1024 paths at once rounded
# differently from starting them 512 or 128 at a time).
BLOCK = 8 * LANES


def on_blocks(fn, *xs):
    """`jax.vmap(fn)(*xs)`, computed `BLOCK` lanes at a time in a loop (the last block
    filled with copies of the last lane), so that each lane's result does not depend on
    how many lanes there are. The loop's trip count is hidden from the compiler, so that
    it never unrolls a short loop into other code."""
    num = jax.tree_util.tree_leaves(xs)[0].shape[0]
    blocks = -(-num // BLOCK)
    extra = blocks * BLOCK - num
    full = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]) if extra else x, xs
    )
    block = jax.tree_util.tree_map(lambda x: x[:BLOCK], full)
    # `fn` is traced once: its jaxpr gives the output's shapes and is the loop's body.
    closed, shape = jax.make_jaxpr(lambda b: jax.vmap(fn)(*b), return_shape=True)(block)
    out = jax.tree_util.tree_map(
        lambda s: jnp.zeros((blocks * BLOCK, *s.shape[1:]), s.dtype), shape
    )

    def body(i, out):
        start = i * BLOCK
        b = jax.tree_util.tree_map(lambda x: jax.lax.dynamic_slice_in_dim(x, start, BLOCK), full)
        flat = jax.core.eval_jaxpr(closed.jaxpr, closed.consts, *jax.tree_util.tree_leaves(b))
        res = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(shape), flat)
        return jax.tree_util.tree_map(
            lambda o, r: jax.lax.dynamic_update_slice_in_dim(o, r, start, 0), out, res
        )

    trips = jax.lax.optimization_barrier(jnp.asarray(blocks, jnp.int32))
    out = jax.lax.fori_loop(0, trips, body, out)
    return jax.tree_util.tree_map(lambda x: x[:num], out)
