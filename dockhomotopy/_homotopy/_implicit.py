"""Derivatives of an answer with respect to `args`, by the implicit function theorem at the
root: dw/dargs = -(dF/dw)^-1 dF/dargs. Nothing is differentiated through the tracking loop."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


def stop_gradient_arrays(tree):
    """`lax.stop_gradient` on the array leaves of any pytree (Modules included)."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.lax.stop_gradient(dynamic), static)


@eqx.filter_custom_jvp
def implicit_root(w, a, args, *, homotopy):
    """Returns the root `w` of `homotopy.target(., a, args)` unchanged, with the derivative
    the implicit function theorem gives it with respect to `args` (none with respect to the
    anchor `a`, on which a tracked root depends only discretely)."""
    del a, args, homotopy
    return w


@implicit_root.def_jvp
def _implicit_root_jvp(primals, tangents, *, homotopy):
    w, a, args = primals
    _, _, t_args = tangents
    w = jax.lax.stop_gradient(w)
    if t_args is None or all(t is None for t in jax.tree_util.tree_leaves(t_args)):
        return w, jnp.zeros_like(w)
    _, df = eqx.filter_jvp(lambda ar: homotopy.target(w, a, ar), (args,), (t_args,))
    jac = jax.jacfwd(lambda v: homotopy.target(v, a, args))(w)
    return w, -jnp.linalg.solve(jac, df)
