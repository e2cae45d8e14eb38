"""Lagrangians φ(q, q̇) and their Euler–Lagrange equations, by autodiff."""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree, Scalar


class AbstractLagrangian(eqx.Module):
    """A running cost φ(q, q̇) of the performance measure L = ∫ φ dt (eq. 2).

    It must be twice differentiable and its Hessian ∂²φ/∂q̇² must be invertible (the
    Legendre condition) so that the Euler–Lagrange equations can be solved for q̈.
    """

    def __call__(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree) -> Scalar:
        raise NotImplementedError

    def acceleration(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree):
        """q̈ of the extremal through (q, q̇) in closed form, or `None` for autodiff.

        Subclasses may override this where the Euler–Lagrange equations have a cheaper
        form; [`dockhomotopy.EulerLagrange`][] falls back to the general autodiff
        expression when it returns `None`.
        """
        return None


class SquaredSpeed(AbstractLagrangian):
    """φ = q̇ᵀq̇, the paper's performance measure (eq. 30).

    Its extremals are straight lines q(t) = C₀ + v t.
    """

    def __call__(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree) -> Scalar:
        del q, args
        return jnp.dot(qdot, qdot)

    def acceleration(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree):
        # Straight lines: q̈ = 0, so Tsit5's error estimate vanishes and one step suffices.
        del q, args
        return jnp.zeros_like(qdot)


def link_cosine_mass(q: Float[Array, " n"], args: PyTree) -> Float[Array, "n n"]:
    """M(q) = I + diag(0, 0, cos²θ₁, …, cos²θ_k) for the planar manipulator's q.

    Symmetric positive definite for every q (its eigenvalues lie in [1, 2]); moving a
    link costs twice as much near θ = 0, π as near θ = ±π/2, so the extremals bend
    towards vertical links.
    """
    del args
    weights = jnp.concatenate([jnp.zeros(2, q.dtype), jnp.cos(q[2:]) ** 2])
    return jnp.diag(1.0 + weights)


class WeightedSpeed(AbstractLagrangian):
    """φ = q̇ᵀ M(q) q̇ with a configuration-dependent, symmetric positive definite M.

    With a non-constant M the extremals are no longer straight lines and the shooting
    integration does real work.

    **Fields:**

    - `mass_matrix`: a function `M(q, args) -> (n, n)`; default
        [`dockhomotopy.link_cosine_mass`][], M(q) = I + diag(0, 0, cos²θ₁, …, cos²θ_k).
    """

    mass_matrix: Callable[[Float[Array, " n"], PyTree], Float[Array, "n n"]] = link_cosine_mass

    def __call__(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree) -> Scalar:
        return qdot @ self.mass_matrix(q, args) @ qdot

    def acceleration(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree):
        # ∂²φ/∂q̇² = 2M and ∂²φ/∂q̇∂q q̇ = 2 (dM/dt) q̇, so the Euler–Lagrange equations read
        # M q̈ = ½ ∂/∂q (q̇ᵀ M q̇) − (dM/dt) q̇: one JVP of M instead of a Hessian of φ.
        mass = lambda q_: self.mass_matrix(q_, args)
        m, mdot = jax.jvp(mass, (q,), (qdot,))
        force = 0.5 * jax.grad(lambda q_: qdot @ mass(q_) @ qdot)(q)
        return jnp.linalg.solve(m, force - mdot @ qdot)


class FunctionLagrangian(AbstractLagrangian):
    """Any JAX function `fn(q, qdot, args) -> scalar` as a Lagrangian.

    **Fields:**

    - `fn`: the running cost φ(q, q̇, args).
    """

    fn: Callable[[Float[Array, " n"], Float[Array, " n"], PyTree], Scalar]

    def __call__(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree) -> Scalar:
        return self.fn(q, qdot, args)


def as_lagrangian(lagrangian) -> AbstractLagrangian:
    """Wrap a plain function `fn(q, qdot, args)` as a Lagrangian; Lagrangians pass through."""
    if isinstance(lagrangian, AbstractLagrangian):
        return lagrangian
    if callable(lagrangian):
        return FunctionLagrangian(lagrangian)
    raise TypeError(
        f"A Lagrangian must be an AbstractLagrangian or a function fn(q, qdot, args), "
        f"got {lagrangian!r}."
    )


class EulerLagrange(eqx.Module):
    """The Euler–Lagrange equations ∂φ/∂q − d/dt ∂φ/∂q̇ = 0 (eq. 5a) as a first-order ODE.

    Expanding the time derivative along a curve, ∂²φ/∂q̇² q̈ + ∂²φ/∂q̇∂q q̇ = ∂φ/∂q, so

        q̈ = (∂²φ/∂q̇²)⁻¹ (∂φ/∂q − ∂²φ/∂q̇∂q q̇),

    with every derivative taken by autodiff. The state is y = (q, q̇, c) where c is the
    accumulated cost, ċ = φ, integrated alongside so that L = c(t_f).

    **Fields:**

    - `lagrangian`: the running cost φ.
    """

    lagrangian: AbstractLagrangian

    def momentum(self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree):
        """∂φ/∂q̇, the generalised momentum."""
        return jax.grad(self.lagrangian, argnums=1)(q, qdot, args)

    def acceleration(
        self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree
    ) -> Float[Array, " n"]:
        """q̈ solved from the Euler–Lagrange equations.

        **Arguments:**

        - `q`: the configuration.
        - `qdot`: the configuration velocity.
        - `args`: passed to φ.

        **Returns:**

        The acceleration q̈ of the extremal through (q, q̇): the Lagrangian's own closed
        form where it has one, otherwise the general autodiff expression.
        """
        closed_form = self.lagrangian.acceleration(q, qdot, args)
        if closed_form is not None:
            return closed_form
        return self.general_acceleration(q, qdot, args)

    def general_acceleration(
        self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree
    ) -> Float[Array, " n"]:
        """q̈ from the general expression (∂²φ/∂q̇²)⁻¹ (∂φ/∂q − ∂²φ/∂q̇∂q q̇), by autodiff."""
        dphi_dq = jax.grad(self.lagrangian, argnums=0)(q, qdot, args)
        momentum = lambda q_, qd_: self.momentum(q_, qd_, args)
        # ∂²φ/∂q̇∂q q̇ is one Jacobian-vector product; ∂²φ/∂q̇² is n of them.
        _, mixed = jax.jvp(lambda q_: momentum(q_, qdot), (q,), (qdot,))
        hessian = jax.jacfwd(momentum, argnums=1)(q, qdot)
        return jnp.linalg.solve(hessian, dphi_dq - mixed)

    def vector_field(self, t: Scalar, y: tuple, args: PyTree) -> tuple:
        """dy/dt for the state y = (q, q̇, c) in physical time."""
        del t
        q, qdot, _ = y
        return qdot, self.acceleration(q, qdot, args), self.lagrangian(q, qdot, args)

    def endpoint_terms(
        self, q: Float[Array, " n"], qdot: Float[Array, " n"], args: PyTree
    ) -> tuple[Float[Array, " n"], Scalar]:
        """The two parts of the transversality row vector g (eq. 7).

        **Returns:**

        `(∂φ/∂q̇, φ − ∂φ/∂q̇ · q̇)` evaluated at (q, q̇).
        """
        phi, momentum = jax.value_and_grad(self.lagrangian, argnums=1)(q, qdot, args)
        return momentum, phi - momentum @ qdot
