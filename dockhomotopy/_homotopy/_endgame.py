"""Landing exactly on alpha = 1 (after HOMPACK's ROOTNF).

Once a step has carried the curve across alpha = 1, the two accepted points around it and
their tangents define a Hermite cubic. Bisection on that cubic estimates the
arc length where alpha = 1; the interpolated point is corrected back onto the curve by
normal-flow Newton steps (well conditioned, since the homotopy's Jacobian keeps full rank
along the curve even where dF/dw is nearly singular) and replaces the bracket end on its
side of alpha = 1. Up to `chord_iters` such chord iterations shrink the bracket (none by
default: Newton starts from the interpolated point); then w is
polished by Newton's method on F(w) = rho(1, w) with alpha held at exactly 1, and the answer
is verified by a fresh evaluation of the residual.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._interpolation import CurvePoint, hermite, select
from ._linalg import AbstractLinearSolver
from ._maps import AbstractHomotopy

_BISECTIONS = 40
_CHORD_CORRECTIONS = 2


class Landing(eqx.Module):
    """What the end game found (see `land_on_one`)."""

    w: Float[Array, " n"]
    converged: Bool[Array, ""]
    finite: Bool[Array, ""]
    residual: Float[Array, ""]
    last_chord: Float[Array, ""]
    num_jac: Int[Array, ""]

    @classmethod
    def shape_of(cls, a: Float[Array, " n"]) -> Landing:
        """The shapes and dtypes (`jax.ShapeDtypeStruct`s) of the landing of a path from
        an anchor like `a`, as `land_on_one` returns it."""
        real = jax.ShapeDtypeStruct((), a.dtype)
        flag = jax.ShapeDtypeStruct((), jnp.bool_)
        count = jax.ShapeDtypeStruct((), jnp.int32)
        return cls(jax.ShapeDtypeStruct(a.shape, a.dtype), flag, flag, real, real, count)


def _alpha_one_with_tangent(p0: CurvePoint, p1: CurvePoint):
    # alpha - 1 changes sign over the bracket, but the cubic need not be monotone there (the
    # curve may be turning back just past alpha = 1), so bisect: it keeps the sign change.
    g0 = p0.y[0] - 1

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        g, _ = hermite(p0, p1, mid)
        same = jnp.sign(g[0] - 1) == jnp.sign(g0)
        return jnp.where(same, mid, lo), jnp.where(same, hi, mid)

    lo, hi = jax.lax.fori_loop(0, _BISECTIONS, bisect, (p0.s, p1.s))
    y, yp = hermite(p0, p1, 0.5 * (lo + hi))
    return y, yp / jnp.linalg.norm(yp)


def land_on_one(
    homotopy: AbstractHomotopy,
    a: Float[Array, " n"],
    args: Any,
    *,
    crossed: Bool[Array, ""],
    previous: CurvePoint,
    current: CurvePoint,
    rtol: float,
    atol: float,
    max_iters: int | Int[Array, ""],
    chord_iters: int | Int[Array, ""],
    linear_solver: AbstractLinearSolver,
) -> Landing:
    """The root of F near where the tracked curve crossed alpha = 1, between the accepted
    points `previous` and `current`.

    Where `crossed` is False nothing is solved and `w` is the last point's w, with its
    residual ||rho(1, w)|| evaluated afresh, so every path reports one.

    **Returns:** a `Landing` with `w` (n), `converged` (the last Newton step met
    `rtol * ||w|| + atol`), `finite`, `residual` ||F(w)||_2, `last_chord` (the distance from
    `previous` to (1, w)), and `num_jac`.
    """

    def chord_cond(c):
        i, lo, hi, z = c
        return crossed & (i < chord_iters) & (jnp.abs(z[0] - 1) > atol)

    def chord_body(c):
        i, lo, hi, _ = c
        z, t = _alpha_one_with_tangent(lo, hi)

        def correct(_, zt):
            z, t = zt
            r, jac = homotopy.value_and_jacobian(z, a, args)
            nt = linear_solver.newton_and_tangent(jac, r, t)
            return z - nt.step, nt.tangent

        # A loop, not unrolled: the Jacobian is compiled once.
        z, t = jax.lax.fori_loop(0, _CHORD_CORRECTIONS, correct, (z, t))
        ok = jnp.all(jnp.isfinite(z)) & jnp.all(jnp.isfinite(t))
        point = CurvePoint(lo.s + jnp.linalg.norm(z - lo.y), z, t)
        lo = select(ok & (z[0] < 1), point, lo)
        hi = select(ok & (z[0] >= 1), point, hi)
        z = jnp.where(ok, z, hi.y)
        return i + 1, lo, hi, z

    chord0 = (jnp.zeros((), jnp.int32), previous, current, current.y)
    chords, lo, hi, z = jax.lax.while_loop(chord_cond, chord_body, chord0)
    guess, _ = _alpha_one_with_tangent(lo, hi)
    w0 = jnp.where(crossed, guess[1:], current.y[1:])

    def cond(c):
        w, k, converged, failed = c
        return crossed & (k < max_iters) & ~converged & ~failed

    def body(c):
        w, k, _, _ = c
        f, jac = homotopy.target_value_and_jacobian(w, a, args)
        dw, _ = linear_solver.newton_step(jac, f)
        w_new = w - dw
        finite = jnp.all(jnp.isfinite(w_new))
        converged = finite & (jnp.linalg.norm(dw) <= rtol * jnp.linalg.norm(w_new) + atol)
        return jnp.where(finite, w_new, w), k + 1, converged, ~finite

    init = (w0, jnp.zeros((), jnp.int32), jnp.array(False), jnp.array(False))
    w, k, converged, failed = jax.lax.while_loop(cond, body, init)
    f = homotopy.target(w, a, args)
    residual = jnp.linalg.norm(f)
    finite = ~failed & jnp.all(jnp.isfinite(f))
    y_end = jnp.concatenate([jnp.ones((1,), w.dtype), w])
    return Landing(
        w=w,
        converged=converged,
        finite=finite,
        residual=jnp.where(jnp.isfinite(residual), residual, jnp.inf),
        last_chord=jnp.linalg.norm(y_end - previous.y),
        num_jac=k + _CHORD_CORRECTIONS * chords,
    )
