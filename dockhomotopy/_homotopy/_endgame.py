"""Landing exactly on alpha = 1 (after HOMPACK's ROOTNF).

Once a step has carried the curve across alpha = 1, the bracketing points (s0, y0) and
(s1, y1) and their tangents define a Hermite cubic. A scalar Newton (secant-safeguarded)
iteration on that cubic finds the arc length where alpha = 1; the interpolated w there is
polished by Newton's method on F(w) = rho(1, w) with alpha held at exactly 1. The answer is
then verified by a fresh evaluation of the residual.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._interpolation import hermite
from ._linalg import square_solve
from ._maps import AbstractHomotopy

_SCALAR_ITERS = 6


class Landing(eqx.Module):
    w: Float[Array, " n"]
    converged: Bool[Array, ""]
    finite: Bool[Array, ""]
    residual: Float[Array, ""]
    last_chord: Float[Array, ""]
    num_jac: Int[Array, ""]


def _alpha_one(s0, y0, yp0, s1, y1, yp1):
    lam0, lam1 = y0[0], y1[0]
    span = lam1 - lam0
    theta = jnp.clip(jnp.where(span != 0, (1 - lam0) / jnp.where(span != 0, span, 1.0), 1.0), 0, 1)
    sigma = s0 + theta * (s1 - s0)
    for _ in range(_SCALAR_ITERS):
        y, yp = hermite(s0, y0, yp0, s1, y1, yp1, sigma)
        g, gp = y[0] - 1, yp[0]
        nxt = sigma - g / jnp.where(gp != 0, gp, 1.0)
        # Stay inside the bracket; fall back to the secant point if Newton leaves it.
        inside = (gp != 0) & (nxt >= s0) & (nxt <= s1)
        sigma = jnp.where(inside, nxt, sigma)
    y, _ = hermite(s0, y0, yp0, s1, y1, yp1, sigma)
    return y


def land_on_one(
    homotopy: AbstractHomotopy,
    a: Float[Array, " n"],
    args: Any,
    *,
    crossed: Bool[Array, ""],
    s0,
    y0,
    yp0,
    s1,
    y1,
    yp1,
    rtol: float,
    atol: float,
    max_iters: int,
    method: str,
) -> Landing:
    """The root of F near where the tracked curve crossed alpha = 1.

    Where `crossed` is False nothing is solved and `w` is the last point's w, with its
    residual ||rho(1, w)|| evaluated afresh, so every path reports one.

    **Returns:** a `Landing` with `w` (n), `converged` (the last Newton step met
    `rtol * ||w|| + atol`), `finite`, `residual` ||F(w)||_2, `last_chord` (the distance from
    the previous accepted point to (1, w)), and `num_jac`.
    """
    guess = _alpha_one(s0, y0, yp0, s1, y1, yp1)
    w0 = jnp.where(crossed, guess[1:], y1[1:])

    def cond(c):
        w, k, converged, failed = c
        return crossed & (k < max_iters) & ~converged & ~failed

    def body(c):
        w, k, _, _ = c
        f, jac = homotopy.target_value_and_jacobian(w, a, args)
        dw, _ = square_solve(jac, f, method)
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
        last_chord=jnp.linalg.norm(y_end - y0),
        num_jac=k,
    )
