"""Derivatives of an answer with respect to `args`, by the implicit function theorem at the
root: dw/dargs = -(dF/dw)^-1 dF/dargs. Nothing is differentiated through the tracking loop.

The rule builds dF/dargs as a matrix with forward mode and applies it to the tangent. The
tangent map is then a matrix product, which JAX can transpose, so `jax.grad` works even when
F itself supports only forward mode (diffrax's `ForwardMode` adjoint, as in the shooting
residuals)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.extend as jex
import jax.numpy as jnp
from jax.interpreters import ad, batching, mlir


def stop_gradient_arrays(tree):
    """`lax.stop_gradient` on the array leaves of any pytree (Modules included)."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.lax.stop_gradient(dynamic), static)


def _apply(jacobians, tangents, out_ndim: int):
    """Sum over leaves of J_leaf . t_leaf, skipping leaves without a tangent."""
    total = None
    for jac, tan in zip(jax.tree_util.tree_leaves(jacobians), jax.tree_util.tree_leaves(tangents)):
        term = jnp.tensordot(jac, tan, axes=jnp.ndim(tan)) if jnp.ndim(tan) else jac * tan
        total = term if total is None else total + term
    return total


def _float_part(tree):
    return eqx.partition(tree, lambda x: eqx.is_inexact_array(x))


def forward_differentiable(fn):
    """Wraps `fn(w, args) -> array` so that `jax.grad` works through it even when `fn`
    supports only forward-mode autodiff: its derivatives are computed as Jacobians with
    `jax.jacfwd` and applied as matrix products.

    Meant for small inputs (a root w and a handful of parameters), as here.

    **Arguments:**

    - `fn`: `fn(w, args)` with `w` a 1-D array and `args` any pytree.

    **Returns:** a function with the same signature and values.
    """

    @eqx.filter_custom_jvp
    def wrapped(w, args):
        return fn(w, args)

    @wrapped.def_jvp
    def _jvp(primals, tangents):
        w, args = primals
        t_w, t_args = tangents
        out = fn(w, args)
        dyn, static = _float_part(args)
        tangent = jnp.zeros_like(out)
        if t_w is not None:
            tangent = tangent + jax.jacfwd(lambda v: fn(v, args))(w) @ t_w
        if t_args is not None:
            t_dyn, _ = _float_part(t_args)
            leaves = [t for t in jax.tree_util.tree_leaves(t_dyn) if t is not None]
            if leaves:
                jacs = jax.jacfwd(lambda d: fn(w, eqx.combine(d, static)))(dyn)
                t_dyn = jax.tree_util.tree_map(
                    lambda d, t: jnp.zeros_like(d) if t is None else t,
                    dyn,
                    t_dyn,
                    is_leaf=lambda x: x is None,
                )
                tangent = tangent + _apply(jacs, t_dyn, jnp.ndim(out))
        return out, tangent

    return wrapped


def _nan_unless(t, ok):
    return jnp.where(ok, t, jnp.where(t == 0, jnp.zeros_like(t), jnp.nan))


# t -> t where ok, NaN where not (0 stays 0): a diagonal linear map that is its own
# transpose. As a primitive, so that jax.grad transposes it into the same map: a product
# by NaN would also turn the zero cotangents of lanes a user masked out into NaN.
_nan_unless_p = jex.core.Primitive("nan_unless")
_nan_unless_p.def_impl(_nan_unless)
_nan_unless_p.def_abstract_eval(lambda t, ok: t)
mlir.register_lowering(_nan_unless_p, mlir.lower_fun(_nan_unless, multiple_results=False))
ad.primitive_jvps[_nan_unless_p] = lambda primals, tangents: (
    _nan_unless_p.bind(*primals),
    _nan_unless_p.bind(ad.instantiate_zeros(tangents[0]), primals[1]),
)
ad.primitive_transposes[_nan_unless_p] = lambda ct, t, ok: [
    _nan_unless_p.bind(ad.instantiate_zeros(ct), ok),
    None,
]


def _nan_unless_batched(args, dims):
    size = next(x.shape[d] for x, d in zip(args, dims) if d is not None)
    t, ok = (batching.bdim_at_front(x, d, size) for x, d in zip(args, dims))
    return _nan_unless_p.bind(t, ok), 0


batching.primitive_batchers[_nan_unless_p] = _nan_unless_batched


@jax.custom_jvp
def nan_tangent_unless(w, ok):
    """`w` unchanged; its derivatives are NaN where `ok` (one flag per row of `w`) is
    False. A path that did not succeed has no root to differentiate: as optimistix does for
    a failed solve, its derivative is NaN rather than the implicit function theorem's
    answer at whatever point the path stopped. A lane whose derivative is not asked for
    (masked out with `jnp.where`, or not used) leaves the others' finite."""
    del ok
    return w


@nan_tangent_unless.defjvp
def _nan_tangent_unless_jvp(primals, tangents):
    w, ok = primals
    t_w, _ = tangents
    return w, _nan_unless_p.bind(t_w, jnp.broadcast_to(ok[..., None], t_w.shape))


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
    target = forward_differentiable(lambda v, ar: homotopy.target(v, a, ar))
    _, df = eqx.filter_jvp(lambda ar: target(w, ar), (args,), (t_args,))
    jac = jax.jacfwd(lambda v: homotopy.target(v, a, args))(w)
    return w, -jnp.linalg.solve(jac, df)
