"""Target motions r_t(t) (eqs. 31 and 32 of the paper)."""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree, Scalar


class AbstractTarget(eqx.Module):
    """A target motion t ↦ r_t(t). Velocity and acceleration come from autodiff."""

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        raise NotImplementedError

    def velocity(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        """ṙ_t(t), by forward-mode autodiff."""
        return jax.jacfwd(self.__call__)(t, args)

    def acceleration(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        """r̈_t(t), by forward-mode autodiff."""
        return jax.jacfwd(self.velocity)(t, args)


class LinearTarget(AbstractTarget):
    """A target in uniform motion, r_t(t) = r₀ + v t.

    The paper's Example 1 (eq. 31) is r₀ = (0, 10, β), v = (10, 10, 0); Examples 2 and 3
    (eq. 32) are r₀ = (0, 10, 0), v = (10, 10, 1). Both vectors are read from `args`, so
    one compiled residual serves a whole sweep over β.

    **Fields:**

    - `position_key`: the key of r₀ in `args`.
    - `velocity_key`: the key of v in `args`.
    """

    position_key: str = eqx.field(static=True, default="r0")
    velocity_key: str = eqx.field(static=True, default="v")

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        """r_t(t) = r₀ + v t.

        **Arguments:**

        - `t`: the (physical) time.
        - `args`: a pytree holding r₀ and v under `position_key` and `velocity_key`.

        **Returns:**

        The target vector at time `t`.
        """
        return jnp.asarray(args[self.position_key]) + jnp.asarray(args[self.velocity_key]) * t

    def velocity(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        return (
            jnp.broadcast_to(
                jnp.asarray(args[self.velocity_key]), jnp.shape(args[self.position_key])
            )
            + 0.0 * t
        )

    def acceleration(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        return jnp.zeros_like(jnp.asarray(args[self.position_key])) + 0.0 * t


class FunctionTarget(AbstractTarget):
    """Any JAX function `fn(t, args) -> r` as a target motion.

    **Fields:**

    - `fn`: the target motion, differentiable in `t`.
    """

    fn: Callable[[Scalar, PyTree], Float[Array, " r"]]

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        return self.fn(t, args)


def as_target(target) -> AbstractTarget:
    """Wrap a plain function `fn(t, args)` as a target; targets pass through."""
    if isinstance(target, AbstractTarget):
        return target
    if callable(target):
        return FunctionTarget(target)
    raise TypeError(
        f"A target must be an AbstractTarget or a function fn(t, args), got {target!r}."
    )
