"""Cubic Hermite interpolation along the curve, in arc length: the predictor, and the end
game's estimate of where alpha = 1."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def hermite(
    s0: Float[Array, ""],
    y0: Float[Array, " n1"],
    yp0: Float[Array, " n1"],
    s1: Float[Array, ""],
    y1: Float[Array, " n1"],
    yp1: Float[Array, " n1"],
    s: Float[Array, ""],
) -> tuple[Float[Array, " n1"], Float[Array, " n1"]]:
    """The cubic through (s0, y0) and (s1, y1) with slopes yp0, yp1, and its derivative,
    at `s` (extrapolating past s1 for the predictor).

    **Returns:** `(y(s), y'(s))`.
    """
    ds = s1 - s0
    ds = jnp.where(ds == 0, 1.0, ds)
    t = (s - s0) / ds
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
