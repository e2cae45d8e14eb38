"""A bounded fixed-point homotopy: the paper's map on a region, an outward field outside it.

The fixed-point homotopy alpha F(w) + (1 - alpha)(w - a) reaches a root from almost every
anchor only if its zero curves stay bounded. When F has roots at infinity (zeros that F
approaches as ||w|| grows), curves follow them out. Here F is blended, outside a region R,
into the outward field (w - c) / r:

    F_R(w) = (1 - sigma(w)) F(w) + sigma(w) (w - c) / r,

where sigma is 0 on R, 1 beyond a shell of relative width `width` around it, and a C²
smoothstep in between. The map tracked is alpha F_R(w) + (1 - alpha)(w - a). On the outer
edge of the shell no point (alpha, w) with alpha in [0, 1] is a zero (componentwise, w - a
and w - c would have opposite signs, which puts w between a and c, inside R), so for almost
every anchor a inside the shell the zero curve is bounded and reaches alpha = 1 (Watson's
theorem on the compact set inside the shell). Its end is either a root of F inside R (sigma
= 0: reported `successful`) or a zero of F_R in the shell, which is not a root of F
(reported `at_bound`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PyTree

from ._maps import AbstractHomotopy, declared_lanes
from ._results import RESULTS


def _smoothstep(t):
    # 6t⁵ − 15t⁴ + 10t³ on [0, 1]: zero first and second derivatives at both ends (C²).
    t = jnp.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


class Region(eqx.Module):
    """A box-like region of R^n, with a shell around it.

    Each coordinate is measured relative to the region, y_i = (w_i − c_i) / r_i, or, for
    coordinates flagged `log` (which must stay positive), y_i = log(w_i / c_i) / log(r_i),
    so that y_i = ±1 at w_i = c_i r_i^{±1}. The region is ||y||_p ≤ 1 (p = `power`, a
    smooth stand-in for the max-norm), the shell 1 < ||y||_p < 1 + `width`.

    **Fields:**

    - `center`: `Float[Array, "n"]` c.
    - `radius`: `Float[Array, "n"]` r (for a `log` coordinate, the ratio r > 1).
    - `log`: `Bool[Array, "n"]` which coordinates are measured on a log scale.
    - `width`: the shell's width, in units of y.
    - `power`: the p of the norm (an even integer).
    """

    center: Float[Array, " n"]
    radius: Float[Array, " n"]
    log: Bool[Array, " n"]
    width: float = eqx.field(static=True, default=1.0)
    power: int = eqx.field(static=True, default=8)

    def __check_init__(self):
        center, radius, log = (np.asarray(x) for x in (self.center, self.radius, self.log))
        if not (center.shape == radius.shape == log.shape and center.ndim == 1):
            raise ValueError(
                f"Region: center, radius and log must have the same shape (n,), got "
                f"{center.shape}, {radius.shape}, {log.shape}"
            )
        if not (np.all(np.isfinite(radius)) and np.all(radius > 0)):
            raise ValueError("Region: every radius must be finite and > 0")
        if np.any(log & ~(radius > 1)) or np.any(log & ~(center > 0)):
            raise ValueError("Region: a log coordinate needs center > 0 and ratio radius > 1")
        if not (self.width > 0 and np.isfinite(self.width)):
            raise ValueError(f"Region: width must be finite and > 0, got {self.width}")
        if not (isinstance(self.power, int) and self.power >= 2 and self.power % 2 == 0):
            raise ValueError(f"Region: power must be an even integer >= 2, got {self.power}")

    def coordinates(self, w: Float[Array, " n"]) -> Float[Array, " n"]:
        """y(w), the point in units of the region (|y_i| ≤ 1 on the region's box)."""
        linear = (w - self.center) / self.radius
        positive = jnp.maximum(w, jnp.finfo(w.dtype).tiny)
        logs = jnp.log(positive / jnp.where(self.log, self.center, 1.0)) / jnp.log(
            jnp.where(self.log, self.radius, 2.0)
        )
        return jnp.where(self.log, logs, linear)

    def weight(self, w: Float[Array, " n"]) -> Float[Array, ""]:
        """sigma(w): 0 on the region, 1 beyond the shell, C² in between."""
        y = self.coordinates(w)
        s = jnp.sum(y**self.power)
        norm = jnp.where(s > 1.0, s, 1.0) ** (1.0 / self.power)
        # A non-positive value of a log coordinate lies beyond every shell.
        outside = jnp.any(self.log & (w <= 0))
        return jnp.where(outside, 1.0, _smoothstep((norm - 1.0) / self.width))

    def contains(self, w: Float[Array, " n"]) -> Bool[Array, ""]:
        """Whether w is in the region itself (sigma(w) = 0)."""
        return self.weight(w) == 0


class BoundedHomotopy(AbstractHomotopy):
    """The fixed-point homotopy of F_R = (1 − σ) F + σ (w − c)/r, bounded by construction.

    See the module docstring for the map and why its curves stay in the region's shell.
    Answers (zeros at alpha = 1) with σ = 0 are roots of F; those in the shell get the
    code `RESULTS.at_bound`. F is never evaluated beyond the shell (σ = 1), so it may be
    singular there (for example at t_f ≤ 0).

    **Fields:**

    - `fn`: `fn(w, args) -> F(w)`.
    - `region`: the [`dockhomotopy.Region`][] where F is trusted.
    """

    fn: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]]
    region: Region

    @property
    def tracking_lanes(self) -> str:
        return declared_lanes(self.fn)

    def bounded_map(self, w: Float[Array, " n"], args: Any) -> Float[Array, " n"]:
        """F_R(w)."""
        sigma = self.region.weight(w)
        # Where sigma = 1, F is not needed and may not be finite: evaluate it at the center.
        trusted = sigma < 1
        f = self.fn(jnp.where(trusted, w, self.region.center), args)
        f = jnp.where(trusted, f, 0.0)
        outward = (w - self.region.center) / self.region.radius
        return (1.0 - sigma) * f + sigma * outward

    def __call__(self, alpha, w, a, args):
        return alpha * self.bounded_map(w, args) + (1 - alpha) * (w - a)

    def target(self, w, a, args):
        return self.bounded_map(w, args)

    def answer_result(self, w: Float[Array, " n"], a: Float[Array, " n"], args: Any) -> RESULTS:
        return RESULTS.where(self.region.contains(w), RESULTS.successful, RESULTS.at_bound)
