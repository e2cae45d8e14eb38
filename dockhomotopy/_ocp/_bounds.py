"""The bounded docking problem: a horizon for t_f and boxes for the other unknowns.

A root of eq. 21 is trusted inside these bounds. The tracker's bounded homotopy
(`dockhomotopy.BoundedHomotopy`) uses them as its region: a zero curve that would run off to
a root at infinity (t_f → ∞, the base flying along with the target) ends in the shell
around the region instead, with its own result code ("no docking within the horizon on
this curve"), never as a root.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Float

from ._scaling import Scaling


class Bounds(eqx.Module):
    """Bounds of the docking problem's unknowns, in units of its `Scaling`.

    - t_f ∈ [`t_min`, `t_max`] × τ (the horizon; measured on a log scale, so the shell
      around it never reaches t_f ≤ 0, where the residual is singular);
    - |q̇(0)ᵢ| ≤ `speed` × V;
    - |dⱼ|, |eⱼ| ≤ `multiplier` × their units (Φ/V and Φτ/V).

    τ, V and Φ are the time, speed and cost scales of the `Scaling`. The defaults hold every
    root found for the paper's examples (the cheapest ones have t_f ≈ 0.6–1.2 τ, |q̇(0)| ≤
    2 V and multipliers within 12 units).

    **Fields:**

    - `t_min`, `t_max`: the horizon, in units of τ (0 < t_min < t_max).
    - `speed`: the bound on each initial velocity, in units of V.
    - `multiplier`: the bound on each multiplier, in its units.
    - `width`: the width of the shell around the region (relative, in the region's units).
    """

    t_min: float = 0.2
    t_max: float = 10.0
    speed: float = 6.0
    multiplier: float = 40.0
    width: float = 1.0

    def __check_init__(self):
        for name in ("t_min", "t_max", "speed", "multiplier", "width"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"Bounds: `{name}` must be a finite number > 0, got {value!r}")
        if not self.t_min < self.t_max:
            raise ValueError(
                f"Bounds: need t_min < t_max, got t_min = {self.t_min}, t_max = {self.t_max}"
            )

    def region(
        self, problem, scaling: Scaling
    ) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"], np.ndarray]:
        """The region in scaled unknowns w̃ = w / S: `(center, radius, log)`.

        **Arguments:**

        - `problem`: the `DockingProblem` (gives the layout of w).
        - `scaling`: the units of w̃; t_f's unit is taken as its time scale.

        **Returns:**

        NumPy arrays of shape `(num_unknowns,)`: the center, the radius (for t_f, the log
        coordinate, the ratio √(t_max / t_min)) and which coordinates are on a log scale.
        """
        n = problem.num_coordinates
        num = problem.num_unknowns
        tau = float(np.asarray(scaling.unknowns)[-1])
        time = scaling.time if np.isfinite(scaling.time) else tau
        lo, hi = self.t_min * time / tau, self.t_max * time / tau
        center = np.zeros(num)
        radius = np.full(num, float(self.multiplier))
        radius[:n] = (
            self.speed
            * (scaling.speed if np.isfinite(scaling.speed) else 1.0)
            / (np.asarray(scaling.unknowns)[:n])
        )
        center[-1] = np.sqrt(lo * hi)
        radius[-1] = np.sqrt(hi / lo)
        log = np.zeros(num, dtype=bool)
        log[-1] = True
        return center, radius, log

    def horizon(self, scaling: Scaling) -> tuple[float, float]:
        """The horizon [t_min, t_max] in seconds."""
        tau = scaling.time if np.isfinite(scaling.time) else float(scaling.unknowns[-1])
        return self.t_min * tau, self.t_max * tau
