"""Lagrangians φ(q, q̇, q̈) with accelerations and their Euler–Poisson equations, by autodiff."""

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PyTree, Scalar


class AbstractAccelerationLagrangian(eqx.Module):
    """A running cost φ(q, q̇, q̈) of the performance measure L = ∫ φ dt.

    It must be three times differentiable and its Hessian ∂²φ/∂q̈² must be invertible (the
    Legendre condition of the second-order problem), so that the Euler–Poisson equations
    can be solved for the fourth derivative q⁗.
    """

    def __call__(
        self,
        q: Float[Array, " n"],
        qdot: Float[Array, " n"],
        qddot: Float[Array, " n"],
        args: PyTree,
    ) -> Scalar:
        raise NotImplementedError

    def fourth_derivative(self, q, qdot, qddot, qdddot, args):
        """q⁗ of the extremal through (q, q̇, q̈, q⃛) in closed form, or `None` for autodiff."""
        return None

    def closed_form_flow(self, q0, qdot0, qddot0, qdddot0, t_f, args):
        """The extremal's state at t_f and its cost in closed form, or `None` to integrate."""
        return None

    def from_momenta(self, q, qdot, p1, p2, args):
        """(q̈, q⃛) of the state (q, q̇) with momenta (p₁, p₂) in closed form, or `None`."""
        return None


def _even_functions(x2: Array) -> tuple[Array, Array, Array, Array]:
    # cosh x, sinh x / x, (cosh x − 1)/x², (sinh x − x)/x³ as functions of x² (all even),
    # by their series near 0 where the quotients cancel, and safe for autodiff at x = 0.
    small = x2 < 1e-2
    safe = jnp.where(small, 1.0, x2)
    x = jnp.sqrt(safe)
    s = x2
    c0 = jnp.where(small, 1 + s / 2 + s**2 / 24 + s**3 / 720, jnp.cosh(x))
    s1 = jnp.where(small, 1 + s / 6 + s**2 / 120 + s**3 / 5040, jnp.sinh(x) / x)
    c2 = jnp.where(small, 1 / 2 + s / 24 + s**2 / 720 + s**3 / 40320, (jnp.cosh(x) - 1) / safe)
    s3 = jnp.where(
        small, 1 / 6 + s / 120 + s**2 / 5040 + s**3 / 362880, (jnp.sinh(x) - x) / (safe * x)
    )
    return c0, s1, c2, s3


class SpeedAccelerationMix(AbstractAccelerationLagrangian):
    """φ = c₁ q̇ᵀq̇ + c₂ q̈ᵀq̈ with constants c₁ ≥ 0, c₂ > 0: the well-posed soft docking cost.

    The Euler–Poisson equations are linear, q⁗ = (c₁/c₂) q̈, so the extremals are known in
    closed form: with k² = c₁/c₂ and x = k t,

        q̈(t) = q̈₀ cosh x + q⃛₀ t sinh x / x,    q(t) = q₀ + q̇₀ t + q̈₀ t² (cosh x − 1)/x²
        + q⃛₀ t³ (sinh x − x)/x³

    (and their derivatives); for c₁ = 0 they are cubics. The cost of an extremal follows
    from the boundary terms alone: ∫ φ dt = ½ [p₁·(q − q₀) + p₂·q̇]₀^t with p₁ = 2(c₁q̇ −
    c₂q⃛) and p₂ = 2c₂q̈ (integrate by parts twice and use the Euler–Poisson equations).

    With c₁ = 0 and a free final time the problem has no minimum against a moving target:
    see [`dockhomotopy.AccelerationNorm`][].

    **Fields:**

    - `speed_weight`: c₁ (cost units s²/m², a radian counted as a metre); default 1.
    - `acceleration_weight`: c₂ (cost units s⁴/m²), > 0; default 1.
    """

    speed_weight: float | Array = 1.0
    acceleration_weight: float | Array = 1.0

    def __check_init__(self):
        for name, value in (
            ("speed_weight", self.speed_weight),
            ("acceleration_weight", self.acceleration_weight),
        ):
            if isinstance(value, int | float) and not (
                value == value and abs(value) != float("inf")
            ):
                raise ValueError(f"SpeedAccelerationMix: {name} must be finite, got {value!r}")
        if isinstance(self.speed_weight, int | float) and self.speed_weight < 0:
            raise ValueError(
                f"SpeedAccelerationMix: speed_weight c1 must be >= 0, got {self.speed_weight!r}"
            )
        if isinstance(self.acceleration_weight, int | float) and not self.acceleration_weight > 0:
            raise ValueError(
                "SpeedAccelerationMix: acceleration_weight c2 must be > 0 (the Legendre "
                f"condition), got {self.acceleration_weight!r}"
            )

    def __call__(self, q, qdot, qddot, args) -> Scalar:
        del q, args
        return self.speed_weight * jnp.dot(qdot, qdot) + self.acceleration_weight * jnp.dot(
            qddot, qddot
        )

    def fourth_derivative(self, q, qdot, qddot, qdddot, args):
        del q, qdot, qdddot, args
        return (self.speed_weight / self.acceleration_weight) * qddot

    def from_momenta(self, q, qdot, p1, p2, args):
        # p₂ = 2c₂q̈ and p₁ = 2c₁q̇ − 2c₂q⃛.
        del q, args
        c1, c2 = self.speed_weight, self.acceleration_weight
        return p2 / (2 * c2), (2 * c1 * qdot - p1) / (2 * c2)

    def closed_form_flow(self, q0, qdot0, qddot0, qdddot0, t_f, args):
        del args
        c1, c2 = self.speed_weight, self.acceleration_weight
        k2 = c1 / c2
        c0, s1, c2_, s3 = _even_functions(k2 * t_f**2)
        t = t_f
        q = q0 + qdot0 * t + qddot0 * t**2 * c2_ + qdddot0 * t**3 * s3
        qdot = qdot0 + qddot0 * t * s1 + qdddot0 * t**2 * c2_
        qddot = qddot0 * c0 + qdddot0 * t * s1
        qdddot = qddot0 * k2 * t * s1 + qdddot0 * c0

        def boundary(dq, qd, qdd, qddd):
            return (c1 * qd - c2 * qddd) @ dq + c2 * qdd @ qd

        cost = boundary(q - q0, qdot, qddot, qdddot) - boundary(
            jnp.zeros_like(q0), qdot0, qddot0, qdddot0
        )
        return (q, qdot, qddot, qdddot), cost


class AccelerationNorm(SpeedAccelerationMix):
    """φ = q̈ᵀq̈, the acceleration norm (`SpeedAccelerationMix` with c₁ = 0, c₂ = 1).

    !!! warning "No minimum with a free final time against a moving target"

        Every motion from rest that ends at the target's velocity changes its velocity by
        Δv, and ∫ q̈ᵀq̈ dt ≥ |Δv|²/t_f (Cauchy–Schwarz), a bound that goes to 0 as t_f → ∞;
        and waiting is free. Problem 2 with this φ has infimum 0 and no root but at
        infinity (t_f → ∞); see `docs/formulation.md`. The mix with c₁ > 0 is well posed.
    """

    def __init__(self):
        self.speed_weight = 0.0
        self.acceleration_weight = 1.0


class FunctionAccelerationLagrangian(AbstractAccelerationLagrangian):
    """Any JAX function `fn(q, qdot, qddot, args) -> scalar` as a Lagrangian φ(q, q̇, q̈).

    **Fields:**

    - `fn`: the running cost.
    """

    fn: Callable

    def __call__(self, q, qdot, qddot, args) -> Scalar:
        return self.fn(q, qdot, qddot, args)


def as_acceleration_lagrangian(lagrangian) -> AbstractAccelerationLagrangian:
    """Wrap a plain function `fn(q, qdot, qddot, args)`; Lagrangians pass through."""
    if isinstance(lagrangian, AbstractAccelerationLagrangian):
        return lagrangian
    if callable(lagrangian):
        return FunctionAccelerationLagrangian(lagrangian)
    raise TypeError(
        "A Lagrangian with accelerations must be an AbstractAccelerationLagrangian or a "
        f"function fn(q, qdot, qddot, args), got {lagrangian!r}."
    )


class PoissonState(NamedTuple):
    """The state of the second-order extremals: q, q̇, q̈, q⃛ (each `(n,)`) and the cost."""

    q: Float[Array, " n"]
    qdot: Float[Array, " n"]
    qddot: Float[Array, " n"]
    qdddot: Float[Array, " n"]
    cost: Scalar


class EulerPoisson(eqx.Module):
    """The Euler–Poisson equations ∂φ/∂q − d/dt ∂φ/∂q̇ + d²/dt² ∂φ/∂q̈ = 0 as a first-order
    ODE on the 4n state y = (q, q̇, q̈, q⃛) and the accumulated cost.

    Along a curve, d²/dt² ∂φ/∂q̈ = W q⁗ + (the terms without q⁗), with W = ∂²φ/∂q̈², so

        q⁗ = W⁻¹ (d/dt ∂φ/∂q̇ − ∂φ/∂q − [d²/dt² ∂φ/∂q̈ without its q⁗ term]),

    every derivative taken by autodiff (nested Jacobian-vector products along the state's
    own derivative).

    **Fields:**

    - `lagrangian`: the running cost φ(q, q̇, q̈).
    """

    lagrangian: AbstractAccelerationLagrangian

    def momenta(self, q, qdot, qddot, qdddot, args) -> tuple[Array, Array]:
        """The momenta p₁ = ∂φ/∂q̇ − d/dt ∂φ/∂q̈ and p₂ = ∂φ/∂q̈ at the state."""
        p2_of = lambda *x: jax.grad(self.lagrangian, argnums=2)(*x, args)
        p2, p2dot = jax.jvp(p2_of, (q, qdot, qddot), (qdot, qddot, qdddot))
        p1 = jax.grad(self.lagrangian, argnums=1)(q, qdot, qddot, args) - p2dot
        return p1, p2

    def jerk(self, q, qdot, qddot, p1, args) -> Float[Array, " n"]:
        """q⃛ of the state (q, q̇, q̈) whose momentum p₁ = ∂φ/∂q̇ − d/dt ∂φ/∂q̈ is `p1`:
        p₁ is affine in q⃛, with the matrix −W = −∂²φ/∂q̈² (invertible by Legendre)."""
        p2_of = lambda *x: jax.grad(self.lagrangian, argnums=2)(*x, args)
        zero = jnp.zeros_like(qddot)
        _, rest = jax.jvp(p2_of, (q, qdot, qddot), (qdot, qddot, zero))
        weight = jax.jacfwd(p2_of, argnums=2)(q, qdot, qddot)
        dphi_dqdot = jax.grad(self.lagrangian, argnums=1)(q, qdot, qddot, args)
        return jnp.linalg.solve(weight, dphi_dqdot - rest - p1)

    def from_momenta(self, q, qdot, p1, p2, args, iterations: int = 4):
        """The state (q̈, q⃛) at (q, q̇) whose momenta are (p₁, p₂): the Lagrangian's closed
        form, or q̈ from p₂ = ∂φ/∂q̈(q, q̇, q̈) by `iterations` Newton steps from q̈ = 0
        (exact after one for φ quadratic in q̈) and q⃛ from `jerk`."""
        closed = self.lagrangian.from_momenta(q, qdot, p1, p2, args)
        if closed is not None:
            return closed
        p2_of = lambda qdd: jax.grad(self.lagrangian, argnums=2)(q, qdot, qdd, args)
        qddot = jnp.zeros_like(qdot)
        for _ in range(iterations):
            qddot = qddot + jnp.linalg.solve(jax.jacfwd(p2_of)(qddot), p2 - p2_of(qddot))
        return qddot, self.jerk(q, qdot, qddot, p1, args)

    def hamiltonian(self, q, qdot, qddot, qdddot, args) -> Scalar:
        """H = p₁·q̇ + p₂·q̈ − φ, the quantity of the transversality condition."""
        p1, p2 = self.momenta(q, qdot, qddot, qdddot, args)
        return p1 @ qdot + p2 @ qddot - self.lagrangian(q, qdot, qddot, args)

    def general_fourth_derivative(self, q, qdot, qddot, qdddot, args) -> Float[Array, " n"]:
        """q⁗ from the general autodiff expression."""
        phi = self.lagrangian
        p2_of = lambda q_, qd_, qdd_: jax.grad(phi, argnums=2)(q_, qd_, qdd_, args)
        p1_of = lambda q_, qd_, qdd_: jax.grad(phi, argnums=1)(q_, qd_, qdd_, args)
        _, p1dot = jax.jvp(p1_of, (q, qdot, qddot), (qdot, qddot, qdddot))

        def p2dot(q_, qd_, qdd_, qddd_):
            return jax.jvp(p2_of, (q_, qd_, qdd_), (qd_, qdd_, qddd_))[1]

        # d/dt of ṗ₂ along (q̇, q̈, q⃛, q⁗) with the q⁗ direction left out: that part is W q⁗.
        zero = jnp.zeros_like(qdddot)
        _, rest = jax.jvp(p2dot, (q, qdot, qddot, qdddot), (qdot, qddot, qdddot, zero))
        weight = jax.jacfwd(p2_of, argnums=2)(q, qdot, qddot)
        dphi_dq = jax.grad(phi, argnums=0)(q, qdot, qddot, args)
        return jnp.linalg.solve(weight, p1dot - dphi_dq - rest)

    def fourth_derivative(self, q, qdot, qddot, qdddot, args) -> Float[Array, " n"]:
        """q⁗ of the extremal through the state: the Lagrangian's closed form where it has
        one, otherwise the general autodiff expression."""
        closed = self.lagrangian.fourth_derivative(q, qdot, qddot, qdddot, args)
        if closed is not None:
            return closed
        return self.general_fourth_derivative(q, qdot, qddot, qdddot, args)

    def vector_field(self, t: Scalar, y: tuple, args: PyTree) -> tuple:
        """dy/dt for y = (q, q̇, q̈, q⃛, c) in physical time, ċ = φ."""
        del t
        q, qdot, qddot, qdddot, _ = y
        return (
            qdot,
            qddot,
            qdddot,
            self.fourth_derivative(q, qdot, qddot, qdddot, args),
            self.lagrangian(q, qdot, qddot, args),
        )


def poisson_flow(
    shooting, equations: EulerPoisson, q0, qdot0, qddot0, qdddot0, t_f, args
) -> tuple[PoissonState, Bool[Array, ""]]:
    """The end of the second-order extremal from (q₀, q̇₀, q̈₀, q⃛₀) at time t_f, and whether
    it was computed: in closed form when the Lagrangian has one (exact, and `ok` is the
    finiteness of the answer), otherwise integrated by `shooting` (a `Shooting`)."""
    closed = equations.lagrangian.closed_form_flow(q0, qdot0, qddot0, qdddot0, t_f, args)
    if closed is not None:
        (q, qdot, qddot, qdddot), cost = closed
        state = PoissonState(q, qdot, qddot, qdddot, cost)
        ok = jnp.all(jnp.isfinite(jnp.concatenate([q, qdot, qddot, qdddot, cost[None]])))
    else:
        dtype = jnp.result_type(q0, qddot0, t_f)
        y0 = (q0, qdot0, qddot0, qdddot0, jnp.zeros((), dtype))
        y, ok = shooting.integrate(equations, y0, t_f, args)
        state = PoissonState(*y)
    return PoissonState(*(jnp.where(ok, y, jnp.nan) for y in state)), ok
