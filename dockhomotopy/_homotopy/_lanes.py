"""Lanes: every vectorised program of the tracker computes each anchor the same way,
whatever the batch it is in."""

from __future__ import annotations

import jax
import jax.numpy as jnp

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
    lanes with copies of its last lane."""
    extra = padded(num) - num
    if extra == 0:
        return tree
    return jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]), tree
    )


def on_lanes(fn, *xs):
    """`jax.vmap(fn)(*xs)`, computed on a multiple of `LANES` lanes (see `LANES`)."""
    num = jax.tree_util.tree_leaves(xs)[0].shape[0]
    out = jax.vmap(fn)(*pad_lanes(xs, num))
    return jax.tree_util.tree_map(lambda x: x[:num], out)
