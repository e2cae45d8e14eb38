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

`polish` takes the same Newton steps on a map from an answer found by tracking a cheaper
approximation of it.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._interpolation import CurvePoint, hermite, select
from ._lanes import any_lane
from ._linalg import AbstractLinearSolver
from ._maps import AbstractHomotopy

_BISECTIONS = 40
_CHORD_CORRECTIONS = 2
# The phases of the end game's loop.
_CHORD, _NEWTON, _DONE = 0, 1, 2


class Landing(eqx.Module):
    """Where a path landed on alpha = 1: by the tracker's end game, or by `polish`.

    **Fields:** `w` (n), the answer; `converged`, whether the last Newton step met its
    tolerance; `finite`; `residual`, ||rho(1, w)||_2 evaluated afresh; `last_chord`, the
    distance from the last accepted point before alpha = 1 (for `polish`, the distance the
    polish moved w); `num_jac`, the Jacobians evaluated.
    """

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


class _EndGame(eqx.Module):
    # The end game's loop: its phase, the chord iterations done and the corrections done
    # in the current one, the bracket (lo, hi) around alpha = 1 and the point (z, t)
    # being corrected, Newton's iterate w, its count and flags.
    phase: Int[Array, ""]
    chords: Int[Array, ""]
    j: Int[Array, ""]
    lo: CurvePoint
    hi: CurvePoint
    z: Float[Array, " n1"]
    t: Float[Array, " n1"]
    w: Float[Array, " n"]
    k: Int[Array, ""]
    converged: Bool[Array, ""]
    failed: Bool[Array, ""]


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


def _newton(linear_solver, jac_w, r, w, rtol, atol):
    # One Newton step on F(w) = rho(1, w): the new w, whether it is finite, and whether the
    # step met `rtol * ||w_new|| + atol`.
    dw, _ = linear_solver.newton_step(jac_w, r)
    w_new = w - dw
    finite = jnp.all(jnp.isfinite(w_new))
    converged = finite & (jnp.linalg.norm(dw) <= rtol * jnp.linalg.norm(w_new) + atol)
    return w_new, finite, converged


def _fresh_residual(homotopy, w, a, args):
    # ||rho(1, w)||_2 evaluated afresh (inf where it is not finite), and whether F(w) is.
    f = homotopy.target(w, a, args)
    residual = jnp.linalg.norm(f)
    return jnp.all(jnp.isfinite(f)), jnp.where(jnp.isfinite(residual), residual, jnp.inf)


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

    # One loop, and one evaluation of the map's Jacobian in it (so that it is compiled
    # once): chord corrections at y = z, then Newton's steps at y = (1, w), where the
    # map's Jacobian less its alpha column is F's.
    one = jnp.ones((1,), current.y.dtype)
    # Where the chord iterations are over: Newton's steps, unless there are none to take.
    after_chords = jnp.where(max_iters > 0, _NEWTON, _DONE)

    def chords_go_on(i, z):
        return (i < chord_iters) & (jnp.abs(z[0] - 1) > atol)

    def chord(c, jac, r):
        # A chord correction at y = z: a normal-flow Newton step back onto the curve; the
        # chord's second one replaces the bracket's end on its side of alpha = 1.
        lo, hi = c.lo, c.hi
        nt = linear_solver.newton_and_tangent(jac, r, c.t)
        z, t, j = c.z - nt.step, nt.tangent, c.j + 1
        chord_done = (c.phase == _CHORD) & (j == _CHORD_CORRECTIONS)
        ok = jnp.all(jnp.isfinite(z)) & jnp.all(jnp.isfinite(t))
        point = CurvePoint(lo.s + jnp.linalg.norm(z - lo.y), z, t)
        lo = select(chord_done & ok & (z[0] < 1), point, lo)
        hi = select(chord_done & ok & (z[0] >= 1), point, hi)
        z = jnp.where(chord_done & ~ok, hi.y, z)
        chords = c.chords + chord_done
        more = chords_go_on(chords, z)
        z_next, t_next = _alpha_one_with_tangent(lo, hi)
        restart = chord_done & more
        z, t = jnp.where(restart, z_next, z), jnp.where(restart, t_next, t)
        return lo, hi, z, t, jnp.where(chord_done, 0, j), chords, chord_done, more, z_next[1:]

    def no_chord(c, jac, r):
        # Where no lane is in a chord: the chord's state as it was. (`chord` also moves the
        # z, t and j of a lane past its chords, which that lane never reads again.)
        del jac, r
        false = jnp.zeros((), bool)
        return c.lo, c.hi, c.z, c.t, c.j, c.chords, false, false, c.w

    def body(c):
        in_chord, in_newton = c.phase == _CHORD, c.phase == _NEWTON
        y = jnp.where(in_chord, c.z, jnp.concatenate([one, c.w]))
        r, jac = homotopy.value_and_jacobian(y, a, args)
        # The chord's solve and bisections run only where a lane (of all those under
        # `vmap`) is in a chord: on a first try without chords, none is.
        lo, hi, z, t, j, chords, chord_done, more, w_chord = jax.lax.cond(
            any_lane(in_chord), chord, no_chord, c, jac, r
        )
        # A Newton step on F(w) = rho(1, w), alpha held at exactly 1.
        w_new, finite, converged = _newton(linear_solver, jac[:, 1:], r, c.w, rtol, atol)
        k = c.k + 1
        newton_over = ~finite | converged | (k >= max_iters)
        phase = jnp.where(
            in_chord,
            jnp.where(chord_done, jnp.where(more, _CHORD, after_chords), _CHORD),
            jnp.where(in_newton & ~newton_over, _NEWTON, _DONE),
        )
        return _EndGame(
            phase=phase.astype(jnp.int32),
            chords=chords,
            j=j,
            lo=lo,
            hi=hi,
            z=z,
            t=t,
            w=jnp.where(
                in_chord, jnp.where(chord_done & ~more, w_chord, c.w),
                jnp.where(in_newton & finite, w_new, c.w),
            ),
            k=jnp.where(in_newton, k, c.k),
            converged=jnp.where(in_newton, converged, c.converged),
            failed=jnp.where(in_newton, ~finite, c.failed),
        )  # fmt: skip

    z0, t0 = _alpha_one_with_tangent(previous, current)
    chord_first = chords_go_on(jnp.zeros((), jnp.int32), current.y)
    phase0 = jnp.where(crossed, jnp.where(chord_first, _CHORD, after_chords), _DONE)
    init = _EndGame(
        phase=phase0.astype(jnp.int32),
        chords=jnp.zeros((), jnp.int32),
        j=jnp.zeros((), jnp.int32),
        lo=previous,
        hi=current,
        z=z0,
        t=t0,
        w=jnp.where(crossed, z0[1:], current.y[1:]),
        k=jnp.zeros((), jnp.int32),
        converged=jnp.array(False),
        failed=jnp.array(False),
    )
    c = jax.lax.while_loop(lambda c: c.phase != _DONE, body, init)
    w, converged, failed = c.w, c.converged, c.failed
    finite, residual = _fresh_residual(homotopy, w, a, args)
    y_end = jnp.concatenate([one, w])
    return Landing(
        w=w,
        converged=converged,
        finite=~failed & finite,
        residual=residual,
        last_chord=jnp.linalg.norm(y_end - previous.y),
        num_jac=c.k + _CHORD_CORRECTIONS * c.chords,
    )


def polish(
    homotopy: AbstractHomotopy,
    w: Float[Array, " n"],
    a: Float[Array, " n"],
    args: Any,
    *,
    rtol: float,
    atol: float,
    max_iters: int,
    linear_solver: AbstractLinearSolver,
) -> Landing:
    """Newton's method on F(w) = rho(1, w) of `homotopy`, from an answer `w` found on
    another map (a cheaper approximation of this one).

    Steps stop once one is within `rtol * ||w|| + atol`, after `max_iters`, or where a step
    is not finite (then `w` is the last finite iterate).

    **Returns:** a `Landing` with the polished `w` (n), `converged`, `finite`, `residual`
    ||F(w)||_2 evaluated afresh, `last_chord` (the distance the polish moved w) and
    `num_jac` (the Jacobians evaluated).
    """

    def go_on(c):
        _, k, converged, failed = c
        return (k < max_iters) & ~converged & ~failed

    def body(c):
        v, k, _, _ = c
        r, jac = homotopy.target_value_and_jacobian(v, a, args)
        v_new, finite, converged = _newton(linear_solver, jac, r, v, rtol, atol)
        return jnp.where(finite, v_new, v), k + 1, converged, ~finite

    init = (w, jnp.zeros((), jnp.int32), jnp.array(False), jnp.array(False))
    v, k, converged, failed = jax.lax.while_loop(go_on, body, init)
    finite, residual = _fresh_residual(homotopy, v, a, args)
    return Landing(
        w=v,
        converged=converged,
        finite=~failed & finite,
        residual=residual,
        last_chord=jnp.linalg.norm(v - w),
        num_jac=k,
    )
