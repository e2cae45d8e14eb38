"""Characteristic scales of a docking problem, and the scaled residual D⁻¹ F(S w̃).

A tolerance, an anchor box or a step size means something only in units of the problem.
`Scaling` holds the diagonal S (unknowns) and D (equations), derived from the problem's own
data by `DockingProblem.scaling(args)`, or set by hand. Roots are the same: w = S w̃.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree


class Scaling(eqx.Module):
    """A diagonal change of units for the unknowns and the equations of a residual.

    The scaled residual is F̃(w̃) = F(S w̃) / D, with `S = unknowns` and `D = equations`
    (positive vectors of shape `(N,)`); w̃ = w / S. The roots of F̃ are the roots of F
    divided by S, so a root found in scaled units is a root of the unscaled problem.

    **Fields:**

    - `unknowns`: `Float[Array, "N"]` S, the unit of each unknown.
    - `equations`: `Float[Array, "N"]` D, the unit of each equation.
    - `length`, `time`, `speed`, `cost`: the characteristic scales S and D were made from
        (m, s, m/s and cost units), kept for reports; NaN when set by hand.
    """

    unknowns: Float[Array, " N"]
    equations: Float[Array, " N"]
    length: float = eqx.field(static=True, default=float("nan"))
    time: float = eqx.field(static=True, default=float("nan"))
    speed: float = eqx.field(static=True, default=float("nan"))
    cost: float = eqx.field(static=True, default=float("nan"))

    def __check_init__(self):
        s, d = np.asarray(self.unknowns), np.asarray(self.equations)
        if s.ndim != 1 or s.shape != d.shape:
            raise ValueError(
                f"Scaling: unknowns and equations must be vectors of the same length, got "
                f"shapes {s.shape} and {d.shape}"
            )
        for name, x in (("unknowns", s), ("equations", d)):
            if not (np.all(np.isfinite(x)) and np.all(x > 0)):
                raise ValueError(f"Scaling: every entry of `{name}` must be finite and > 0")

    @classmethod
    def identity(cls, num_unknowns: int) -> Scaling:
        """No scaling (S = D = 1)."""
        one = jnp.ones(num_unknowns)
        return cls(one, one)

    def to_scaled(self, w: Float[Array, "... N"]) -> Float[Array, "... N"]:
        """w̃ = w / S."""
        return jnp.asarray(w) / self.unknowns

    def from_scaled(self, w_scaled: Float[Array, "... N"]) -> Float[Array, "... N"]:
        """w = S w̃."""
        return jnp.asarray(w_scaled) * self.unknowns

    def scaled_residual(self, problem, w_scaled: Float[Array, " N"], args: PyTree):
        """F̃(w̃) = F(S w̃) / D for `problem.residual`."""
        return problem.residual(self.from_scaled(w_scaled), args) / self.equations


def characteristic_scales(problem, args: PyTree) -> dict[str, float]:
    """Length, speed, time and cost scales of a docking problem, from its own data.

    - length ℓ: the robot's own length, the largest column norm of J(C₀) (the longest
      link for the planar robot; a coordinate that moves the end effector by ℓ per unit);
    - speed V: the root-mean-square of the target's matched velocity components at t = 0
      (ℓ / 1 s for a target at rest);
    - time τ = ℓ / V;
    - cost rate Φ = φ(C₀, q̇) for a velocity q̇ of norm ‖ṙ_t(0)‖ on the matched
      components (every coordinate moving alike): the cost per second of moving as fast as
      the target.

    Coordinates are taken as commensurate (a radian of a link angle against a metre of the
    base), as the cost φ = q̇ᵀq̇ of the paper takes them.

    **Returns:** a dict with keys `length`, `speed`, `time`, `cost` (floats).
    """
    c0 = problem.initial_configuration(args)
    n = problem.num_coordinates
    match = list(problem.match)
    jac = np.asarray(problem.robot.jacobian(c0, args))
    length = max(float(np.max(np.linalg.norm(jac, axis=0))), 1e-12)
    velocity = np.asarray(problem.target.velocity(0.0, args))[match]
    speed = float(np.sqrt(np.mean(velocity**2)))
    if not speed > 1e-8 * length:
        speed = length / 1.0
    time = length / speed
    norm = max(float(np.linalg.norm(velocity)), speed)
    qdot = jnp.full((n,), norm / np.sqrt(n))
    cost = max(abs(float(problem.lagrangian(c0, qdot, args))), 1e-12)
    return {"length": length, "speed": speed, "time": time, "cost": cost}


def derived_scaling(problem, args: PyTree) -> Scaling:
    """The `Scaling` of a docking problem from its characteristic scales.

    Unknowns: q̇(0) in units of V; the pose multipliers d in units of Φ / (2V) (φ is
    quadratic in q̇, so ∂φ/∂q̇ is of order 2Φ/V, and ∂F/∂q_f of order one); the velocity
    multipliers e in units of Φτ / (2V) (their gradients vⱼ are of order 1/τ); t_f in units
    of τ. Equations: stationarity in Φ / V, the pose conditions in ℓ (angles in radians),
    the velocity conditions in V, transversality in Φ.

    For the paper's Examples 2 and 3 this gives V = 10 m/s, τ = 1 s, Φ = 200: S = 10 on
    q̇(0) and the multipliers, 1 on t_f; D = 20, 10, 10, 200. Measured on Example 3 (256
    anchors, bounded homotopy), other choices reached fewer roots: see benchmarks/README.md.
    """
    scales = characteristic_scales(problem, args)
    length, speed, time, cost = (scales[k] for k in ("length", "speed", "time", "cost"))
    n, m, mv = problem.num_coordinates, len(problem.match), len(problem.match_velocity)
    multiplier = cost / (2.0 * speed)
    unknowns = np.concatenate(
        [np.full(n, speed), np.full(m, multiplier), np.full(mv, multiplier * time), [time]]
    )
    equations = np.concatenate(
        [np.full(n, cost / speed), np.full(m, length), np.full(mv, speed), [cost]]
    )
    return Scaling(
        jnp.asarray(unknowns),
        jnp.asarray(equations),
        length=length,
        time=time,
        speed=speed,
        cost=cost,
    )
