"""Robots: forward kinematics r = f(q) for the docking problem (eq. 3 of the paper)."""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ._xla import materialise


@jax.custom_jvp
def _cos_sin(angles: Float[Array, " k"]) -> tuple[Float[Array, " k"], Float[Array, " k"]]:
    # cos θ and sin θ, each evaluated once per angle (`materialise`): otherwise XLA's CPU
    # backend evaluates them again for every element of the kernels that build the
    # kinematics' tangents (9 directions x 6 columns per lane in Example 1's Jacobian).
    # The derivative reuses the two values instead of calling sin and cos afresh.
    return materialise(jnp.cos(angles), jnp.sin(angles))


@_cos_sin.defjvp
def _cos_sin_jvp(primals, tangents):
    (angles,), (dangles,) = primals, tangents
    cos, sin = _cos_sin(angles)
    return (cos, sin), (-sin * dangles, cos * dangles)


class AbstractRobot(eqx.Module):
    """A robot described by its forward kinematics r = f(q) (eq. 3).

    Subclasses provide [`dockhomotopy.AbstractRobot.forward`][] and the sizes
    `num_coordinates` (n) and `num_outputs` (the length of r). The Jacobian
    J = ∂f/∂q comes from autodiff.
    """

    @property
    @abc.abstractmethod
    def num_coordinates(self) -> int:
        """n, the number of configuration coordinates q."""

    @property
    @abc.abstractmethod
    def num_outputs(self) -> int:
        """The length of the end-effector vector r."""

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """Names of the entries of q, used to label unknowns."""
        return tuple(f"q{i}" for i in range(self.num_coordinates))

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        """The unit of each entry of q (e.g. "m", "rad"); default "" (none stated)."""
        return ("",) * self.num_coordinates

    @property
    def angles(self) -> tuple[bool, ...]:
        """Which entries of q are angles (equal modulo 2 pi as poses); default none."""
        return (False,) * self.num_coordinates

    @property
    def output_names(self) -> tuple[str, ...]:
        """Names of the entries of r, used to label conditions and multipliers."""
        return tuple(f"r{i}" for i in range(self.num_outputs))

    @abc.abstractmethod
    def forward(self, q: Float[Array, " n"], args: PyTree) -> Float[Array, " r"]:
        """The end-effector vector r = f(q)."""

    def jacobian(self, q: Float[Array, " n"], args: PyTree) -> Float[Array, "r n"]:
        """J(q) = ∂f/∂q, by forward-mode autodiff."""
        return jax.jacfwd(self.forward)(q, args)


class PlanarManipulator(AbstractRobot):
    """The paper's planar satellite-based manipulator (eq. 29), with any number of links.

    The configuration is q = (x₀, y₀, θ₁, …, θ_k): the base position (its orientation θ₀
    is held fixed by the base controller and dropped from q) and the *absolute* link
    angles. The end-effector vector is its pose r = (x, y, ψ):

        x = x₀ + Σᵢ Lᵢ cos θᵢ,   y = y₀ + Σᵢ Lᵢ sin θᵢ,   ψ = θ_k.

    The link lengths Lᵢ are read from `args[link_lengths_key]` (shape `(k,)`) rather
    than stored here, so that a compiled residual serves several robots and so that
    derivatives with respect to the link lengths are available.

    **Fields:**

    - `num_links`: k, the number of links (the paper uses 3: L = 10, 10, 2 m).
    - `link_lengths_key`: the key of the link lengths in `args`.
    """

    num_links: int = eqx.field(static=True, default=3)
    link_lengths_key: str = eqx.field(static=True, default="link_lengths")

    def __check_init__(self):
        if self.num_links < 1:
            raise ValueError(
                f"PlanarManipulator needs at least one link, got num_links={self.num_links}."
            )

    @property
    def num_coordinates(self) -> int:
        return self.num_links + 2

    @property
    def num_outputs(self) -> int:
        return 3

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return ("x0", "y0") + tuple(f"theta{i + 1}" for i in range(self.num_links))

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("m", "m") + ("rad",) * self.num_links

    @property
    def angles(self) -> tuple[bool, ...]:
        return (False, False) + (True,) * self.num_links

    @property
    def output_names(self) -> tuple[str, ...]:
        return ("x", "y", "psi")

    def link_lengths(self, args: PyTree) -> Float[Array, " k"]:
        """The link lengths from `args`, checked for shape."""
        lengths = jnp.asarray(args[self.link_lengths_key])
        if lengths.shape != (self.num_links,):
            raise ValueError(
                f"PlanarManipulator with {self.num_links} links needs "
                f"args[{self.link_lengths_key!r}] of shape ({self.num_links},), "
                f"got {lengths.shape}."
            )
        return lengths

    def forward(self, q: Float[Array, " n"], args: PyTree) -> Float[Array, " 3"]:
        """The end-effector pose.

        **Arguments:**

        - `q`: the configuration (x₀, y₀, θ₁, …, θ_k).
        - `args`: a pytree holding the link lengths under `link_lengths_key`.

        **Returns:**

        The pose r = (x, y, ψ) of the end-effector, ψ = θ_k.
        """
        lengths = self.link_lengths(args)
        angles = q[2:]
        cos, sin = _cos_sin(angles)
        x = q[0] + jnp.sum(lengths * cos)
        y = q[1] + jnp.sum(lengths * sin)
        return jnp.stack([x, y, angles[-1]])

    def jacobian(self, q: Float[Array, " n"], args: PyTree) -> Float[Array, "3 n"]:
        """J(q) = ∂f/∂q in closed form (the same as autodiff's, and cheaper to differentiate
        again): ∂x/∂θᵢ = −Lᵢ sin θᵢ, ∂y/∂θᵢ = Lᵢ cos θᵢ, ∂ψ/∂θ_k = 1.
        """
        lengths = self.link_lengths(args)
        angles = q[2:]
        k = self.num_links
        dtype = jnp.result_type(q, lengths)
        base = jnp.eye(3, 2, dtype=dtype)
        cos, sin = _cos_sin(angles)
        links = jnp.stack(
            [
                -lengths * sin,
                lengths * cos,
                jnp.zeros((k,), dtype).at[-1].set(1.0),
            ]
        )
        return jnp.concatenate([base, links], axis=1)

    def joint_positions(
        self, q: Float[Array, "*batch n"], args: PyTree
    ) -> Float[Array, "*batch k+1 2"]:
        """Positions of the base and of the end of every link, for drawing the arm.

        **Arguments:**

        - `q`: one configuration or a batch of them.
        - `args`: a pytree holding the link lengths.

        **Returns:**

        The base position followed by the k link end points, shape `(*batch, k + 1, 2)`.
        """
        lengths = self.link_lengths(args)
        angles = q[..., 2:]
        steps = jnp.stack([lengths * jnp.cos(angles), lengths * jnp.sin(angles)], axis=-1)
        base = q[..., None, :2]
        return jnp.concatenate([base, base + jnp.cumsum(steps, axis=-2)], axis=-2)
