"""Points on the curve, and cubic Hermite interpolation between two of them in arc length:
the predictor, and the end game's estimate of where alpha = 1."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float


class CurvePoint(eqx.Module):
    """A point of the tracked curve.

    **Attributes:**

    - `s`: `Float[Array, ""]` its arc length from the start.
    - `y`: `Float[Array, "n+1"]` the point `(alpha, w)`.
    - `tangent`: `Float[Array, "n+1"]` the unit tangent y'(s) there.
    """

    s: Float[Array, ""]
    y: Float[Array, " n1"]
    tangent: Float[Array, " n1"]


def select(pred: Bool[Array, ""], new, old):
    """`new` where `pred`, else `old`: one `jnp.where` per leaf of two equal pytrees."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), new, old)


def hermite(
    p0: CurvePoint, p1: CurvePoint, s: Float[Array, ""]
) -> tuple[Float[Array, " n1"], Float[Array, " n1"]]:
    """The cubic through `p0.y` and `p1.y` with slopes `p0.tangent`, `p1.tangent` in arc
    length, and its derivative, at `s` (extrapolating past `p1.s` for the predictor).

    **Returns:** `(y(s), y'(s))`.
    """
    y0, yp0, y1, yp1 = p0.y, p0.tangent, p1.y, p1.tangent
    ds = p1.s - p0.s
    ds = jnp.where(ds == 0, 1.0, ds)
    t = (s - p0.s) / ds
    t2, t3 = t * t, t * t * t
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = t3 - 2 * t2 + t
    h01 = -2 * t3 + 3 * t2
    h11 = t3 - t2
    d00 = 6 * t2 - 6 * t
    d10 = 3 * t2 - 4 * t + 1
    d01 = -6 * t2 + 6 * t
    d11 = 3 * t2 - 2 * t
    y = h00 * y0 + h10 * ds * yp0 + h01 * y1 + h11 * ds * yp1
    yp = (d00 * y0 + d01 * y1) / ds + d10 * yp0 + d11 * yp1
    return y, yp
