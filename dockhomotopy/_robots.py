"""Robots: forward kinematics r = f(q) for the docking problem (eq. 3 of the paper)."""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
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


def _check_positive(name: str, value, shape: tuple[int, ...]) -> Float[Array, "..."]:
    # Shapes always (at trace time); signs only where the values are concrete (not traced).
    value = jnp.asarray(value)
    if value.shape != shape:
        raise ValueError(
            f"FreeFloatingManipulator needs {name} of shape {shape}, got {value.shape}."
        )
    try:
        concrete = np.asarray(value)
    except jax.errors.TracerArrayConversionError:
        return value  # traced: checked where the values were concrete
    if not np.all(np.isfinite(concrete) & (concrete > 0)):
        raise ValueError(f"FreeFloatingManipulator needs {name} > 0, got {concrete.tolist()}.")
    return value


class FreeFloatingManipulator(AbstractRobot):
    """The paper's planar arm on a free-floating base: no thrusters, the base's position
    is the reaction to the joints' motion.

    The coordinates are the *absolute* link angles only, q = (θ₁, …, θ_k). The base's
    attitude θ₀ is held (reaction wheels, as in the paper); its position is not
    controlled. With zero initial momentum and no external force the system's centre of
    mass c stays where it was at q = C₀. Body i (the base is body 0, the first joint at
    its centre of mass; link i a uniform rod, its centre of mass at its middle) has mass
    mᵢ, so

        M c = M b + Σⱼ (mⱼ Lⱼ/2 + Lⱼ Σ_{i>j} mᵢ) uⱼ,   uⱼ = (cos θⱼ, sin θⱼ),

    with M = m₀ + Σ mᵢ and b the base position. Hence b(q) = c − Σⱼ wⱼ uⱼ with
    wⱼ = (mⱼ Lⱼ/2 + Lⱼ Σ_{i>j} mᵢ)/M, and the end-effector pose is

        (x, y) = c + Σⱼ ℓⱼ uⱼ,   ℓⱼ = Lⱼ − wⱼ,   ψ = θ_k:

    a fixed-base arm at c with shorter "virtual" links ℓⱼ (Vafa and Dubowsky's virtual
    manipulator). c is fixed by the base's position at the start:
    c = b(C₀) + Σⱼ wⱼ uⱼ(C₀).

    The parameters are array leaves in `args` (one compiled residual serves many robots):

    - `args["link_lengths"]`: Lᵢ (m), shape `(k,)`;
    - `args["link_masses"]`: mᵢ (kg), shape `(k,)`;
    - `args["base_mass"]`: m₀ (kg), a scalar;
    - `args["base_position"]`: b(C₀) (m), shape `(2,)`, the base's position at t = 0;
    - `args["C0"]`: C₀, shape `(k,)` (the key is `initial_key`);
    - `args["link_inertias"]`, `args["base_inertia"]` (kg m², about each body's centre of
      mass), optional: they do not enter the kinematics (the attitude is held, so the
      angular momentum goes to the wheels) and are used only by
      [`dockhomotopy.FreeFloatingManipulator.angular_momentum`][].

    Lengths and masses must be > 0 and of these shapes; `check_args` says which is not, in
    one line (the checks run whenever the values are concrete).

    **Fields:**

    - `num_links`: k (default 3, the paper's arm).
    - `initial_key`: the key of C₀ in `args` (the problem's `initial_key`).
    """

    num_links: int = eqx.field(static=True, default=3)
    initial_key: str = eqx.field(static=True, default="C0")

    def __check_init__(self):
        if self.num_links < 1:
            raise ValueError(
                f"FreeFloatingManipulator needs at least one link, got num_links={self.num_links}."
            )

    @property
    def num_coordinates(self) -> int:
        return self.num_links

    @property
    def num_outputs(self) -> int:
        return 3

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(f"theta{i + 1}" for i in range(self.num_links))

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("rad",) * self.num_links

    @property
    def angles(self) -> tuple[bool, ...]:
        return (True,) * self.num_links

    @property
    def output_names(self) -> tuple[str, ...]:
        return ("x", "y", "psi")

    def check_args(self, args: PyTree) -> dict[str, Float[Array, "..."]]:
        """The robot's parameters from `args`, checked.

        **Arguments:**

        - `args`: a pytree with the keys listed in the class docstring.

        **Returns:**

        A dict with `link_lengths` (k,), `link_masses` (k,), `base_mass` (), `base_position`
        (2,), `C0` (k,). Raises a one-line `ValueError` for a missing key, a wrong shape or
        (for concrete values) a length or mass ≤ 0.
        """
        k = self.num_links
        missing = [
            key
            for key in (
                "link_lengths",
                "link_masses",
                "base_mass",
                "base_position",
                self.initial_key,
            )
            if key not in args
        ]
        if missing:
            raise ValueError(f"FreeFloatingManipulator: args lacks {', '.join(missing)}.")
        out = {
            "link_lengths": _check_positive("link_lengths", args["link_lengths"], (k,)),
            "link_masses": _check_positive("link_masses", args["link_masses"], (k,)),
            "base_mass": _check_positive("base_mass", args["base_mass"], ()),
        }
        for name, key, shape in (
            ("base_position", "base_position", (2,)),
            ("C0", self.initial_key, (k,)),
        ):
            value = jnp.asarray(args[key])
            if value.shape != shape:
                raise ValueError(
                    f"FreeFloatingManipulator needs {key} of shape {shape}, got {value.shape}."
                )
            out[name] = value
        for key, shape in (("link_inertias", (k,)), ("base_inertia", ())):
            if key in args:
                _check_positive(key, args[key], shape)
        return out

    def reaction_weights(self, args: PyTree) -> Float[Array, " k"]:
        """The reaction weights: how far the base moves back per unit of each link's turn.

        **Arguments:**

        - `args`: the robot's parameters.

        **Returns:**

        wⱼ = (mⱼ Lⱼ/2 + Lⱼ Σ_{i>j} mᵢ)/M (m), shape `(k,)`: the base moves by −Σⱼ wⱼ Δuⱼ.
        """
        p = self.check_args(args)
        lengths, masses = p["link_lengths"], p["link_masses"]
        total = p["base_mass"] + jnp.sum(masses)
        outboard = jnp.sum(masses) - jnp.cumsum(masses)  # Σ_{i>j} mᵢ
        return (masses * lengths / 2 + lengths * outboard) / total

    def virtual_lengths(self, args: PyTree) -> Float[Array, " k"]:
        """The virtual link lengths.

        **Arguments:**

        - `args`: the robot's parameters.

        **Returns:**

        ℓⱼ = Lⱼ − wⱼ (m), shape `(k,)`: the links of the fixed-base arm at the centre of mass
        that moves the end effector as this one does.
        """
        return self.check_args(args)["link_lengths"] - self.reaction_weights(args)

    def centre_of_mass(self, args: PyTree) -> Float[Array, " 2"]:
        """The system's centre of mass, fixed by the start.

        **Arguments:**

        - `args`: the robot's parameters.

        **Returns:**

        c = b(C₀) + Σⱼ wⱼ uⱼ(C₀) (m), shape `(2,)`.
        """
        p = self.check_args(args)
        cos, sin = _cos_sin(p["C0"])
        weights = self.reaction_weights(args)
        return p["base_position"] + jnp.stack([jnp.sum(weights * cos), jnp.sum(weights * sin)])

    def forward(self, q: Float[Array, " k"], args: PyTree) -> Float[Array, " 3"]:
        """The end-effector pose, the base's reaction included.

        **Arguments:**

        - `q`: the link angles (θ₁, …, θ_k).
        - `args`: the robot's parameters (see the class docstring).

        **Returns:**

        r = (x, y, ψ) = (c + Σⱼ ℓⱼ uⱼ, θ_k), shape `(3,)`.
        """
        lengths = self.virtual_lengths(args)
        com = self.centre_of_mass(args)
        cos, sin = _cos_sin(q)
        return jnp.stack([com[0] + jnp.sum(lengths * cos), com[1] + jnp.sum(lengths * sin), q[-1]])

    def jacobian(self, q: Float[Array, " k"], args: PyTree) -> Float[Array, "3 k"]:
        """J(q) = ∂f/∂q in closed form: ∂x/∂θⱼ = −ℓⱼ sin θⱼ, ∂y/∂θⱼ = ℓⱼ cos θⱼ,
        ∂ψ/∂θ_k = 1."""
        lengths = self.virtual_lengths(args)
        cos, sin = _cos_sin(q)
        dtype = jnp.result_type(q, lengths)
        last = jnp.zeros((self.num_links,), dtype).at[-1].set(1.0)
        return jnp.stack([-lengths * sin, lengths * cos, last])

    def base_position(self, q: Float[Array, "*batch k"], args: PyTree) -> Float[Array, "*batch 2"]:
        """The base's position, the reaction to the link angles.

        **Arguments:**

        - `q`: one configuration or a batch of them.
        - `args`: the robot's parameters.

        **Returns:**

        b(q) = c − Σⱼ wⱼ uⱼ (m), shape `(*batch, 2)`.
        """
        weights = self.reaction_weights(args)
        steps = weights[:, None] * jnp.stack([jnp.cos(q), jnp.sin(q)], axis=-1)
        return self.centre_of_mass(args) - jnp.sum(steps, axis=-2)

    def joint_positions(
        self, q: Float[Array, "*batch k"], args: PyTree
    ) -> Float[Array, "*batch k+1 2"]:
        """Positions of the base and of the end of every link, for drawing the arm.

        **Arguments:**

        - `q`: one configuration or a batch of them.
        - `args`: the robot's parameters.

        **Returns:**

        The base position b(q) followed by the k link end points, shape `(*batch, k + 1, 2)`.
        """
        lengths = self.check_args(args)["link_lengths"]
        steps = jnp.stack([lengths * jnp.cos(q), lengths * jnp.sin(q)], axis=-1)
        base = self.base_position(q, args)[..., None, :]
        return jnp.concatenate([base, base + jnp.cumsum(steps, axis=-2)], axis=-2)

    def body_centres(
        self, q: Float[Array, "*batch k"], args: PyTree
    ) -> Float[Array, "*batch k+1 2"]:
        """The bodies' centres of mass, from the joints.

        **Arguments:**

        - `q`: one configuration or a batch of them.
        - `args`: the robot's parameters.

        **Returns:**

        The base's position, then the middle of each link (m), shape `(*batch, k + 1, 2)`.
        """
        joints = self.joint_positions(q, args)
        return jnp.concatenate(
            [joints[..., :1, :], 0.5 * (joints[..., :-1, :] + joints[..., 1:, :])], axis=-2
        )

    def system_centre_of_mass(
        self, q: Float[Array, "*batch k"], args: PyTree
    ) -> Float[Array, "*batch 2"]:
        """The centre of mass summed over the bodies, a check of the model.

        **Arguments:**

        - `q`: one configuration or a batch of them.
        - `args`: the robot's parameters.

        **Returns:**

        Σᵢ mᵢ pᵢ / M over the base and the links at q (m), shape `(*batch, 2)`; it equals
        `centre_of_mass(args)` at every q (to rounding).
        """
        p = self.check_args(args)
        masses = jnp.concatenate([p["base_mass"][None], p["link_masses"]])
        centres = self.body_centres(q, args)
        return jnp.sum(masses[:, None] * centres, axis=-2) / jnp.sum(masses)

    def angular_momentum(
        self, q: Float[Array, " k"], qdot: Float[Array, " k"], args: PyTree
    ) -> Float[Array, ""]:
        """The base's and links' angular momentum about the centre of mass (kg m²/s), which
        the reaction wheels must take up (with the opposite sign) to hold the base's attitude.

        **Arguments:**

        - `q`, `qdot`: the link angles and their rates.
        - `args`: the robot's parameters, with `link_inertias` (k,) (default: uniform rods,
            mᵢLᵢ²/12).

        **Returns:**

        H = Σᵢ mᵢ (pᵢ − c) × ṗᵢ + Σᵢ Iᵢ θ̇ᵢ (the base does not turn), a scalar.
        """
        p = self.check_args(args)
        masses = jnp.concatenate([p["base_mass"][None], p["link_masses"]])
        inertias = args.get("link_inertias", p["link_masses"] * p["link_lengths"] ** 2 / 12)
        centres, velocities = jax.jvp(lambda q_: self.body_centres(q_, args), (q,), (qdot,))
        rel = centres - self.centre_of_mass(args)
        cross = rel[:, 0] * velocities[:, 1] - rel[:, 1] * velocities[:, 0]
        return jnp.sum(masses * cross) + jnp.sum(jnp.asarray(inertias) * qdot)
