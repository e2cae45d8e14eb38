"""Lanes one after another: what `jax.vmap` computes, with each lane computed alone.

Under `vmap` a loop whose trip count depends on the lane (an adaptive ODE solve, a curve
tracker's steps) runs until its slowest lane ends, and every iteration costs every lane.
Where one lane's work is large and varies from lane to lane, computing the lanes one after
another in a loop costs the sum of their own work instead. The tracker's pools
(`_homotopy/_batch.py`) and the shooting's integrations (`_ocp/_shooting.py`) use this.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

LANE_CHOICES = ("auto", "sequential", "vectorised")
"""The values of `Shooting.lanes` and `NormalFlow.lanes`: "auto", or the two ways lanes run."""


def _bits(x):
    # The array's bits, so that NaNs and signed zeros compare as they are stored.
    if jnp.issubdtype(x.dtype, jnp.complexfloating):
        return jnp.stack([_bits(x.real), _bits(x.imag)])
    if jnp.issubdtype(x.dtype, jnp.floating):
        return jax.lax.bitcast_convert_type(x, jnp.dtype(f"uint{8 * x.dtype.itemsize}"))
    return x


def map_lanes(fn, xs):
    """`jax.vmap(fn)(xs)`, computed one lane at a time in a loop.

    A lane whose inputs are bitwise those of the lane before reuses its result instead of
    computing it again: padded batches repeat a lane (copies of the last one, or of a
    chosen one), and those copies cost nothing.

    **Arguments:**

    - `fn`: a function of one lane, `fn(x)` with `x` a pytree of arrays.
    - `xs`: that pytree with a leading lane axis of the same length L on every leaf.

    **Returns:** the pytree `fn` returns, with a leading lane axis L on every leaf.
    """
    if jax.tree_util.tree_leaves(xs)[0].shape[0] == 0:
        return jax.vmap(fn)(xs)
    first = jax.tree_util.tree_map(lambda x: x[0], xs)
    shape = jax.eval_shape(fn, first)
    blank = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shape)

    def body(carry, x):
        seen, before, out_before = carry
        same = seen
        for a, b in zip(jax.tree_util.tree_leaves(x), jax.tree_util.tree_leaves(before)):
            same = same & jnp.all(_bits(a) == _bits(b))
        out = jax.lax.cond(same, lambda: out_before, lambda: fn(x))
        return (jnp.array(True), x, out), out

    carry = (jnp.array(False), first, blank)
    _, out = jax.lax.scan(body, carry, xs)
    return out


def lane_by_lane(fn, *trees):
    """`fn(*trees)`, except that under `vmap` its lanes are computed one after another
    (`map_lanes`) instead of side by side.

    Its arrays go through a custom batching rule; the rest (functions, static options) is
    closed over. Nested `vmap`s run their lanes one by one too. Differentiating through it
    is correct, but its JVP is then batched over the tangents as usual: a caller that wants
    derivatives computed lane by lane forms them inside `fn` (as the shooting's custom JVPs
    do, from the primal point alone).
    """
    dynamic, static = eqx.partition(trees, eqx.is_array)
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)

    def apply(leaves):
        return fn(*eqx.combine(jax.tree_util.tree_unflatten(treedef, leaves), static))

    @jax.custom_batching.custom_vmap
    def call(*leaves):
        return apply(list(leaves))

    @call.def_vmap
    def rule(axis_size, in_batched, *leaves):
        del axis_size
        in_batched = list(in_batched)
        if not any(in_batched):  # a JVP's tangent axis, the primal point fixed
            out = apply(list(leaves))
            return out, jax.tree_util.tree_map(lambda _: False, out)

        def one(mapped):
            lane = iter(mapped)
            return call(*[next(lane) if b else x for b, x in zip(in_batched, leaves)])

        out = map_lanes(one, [x for b, x in zip(in_batched, leaves) if b])
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return call(*leaves)
