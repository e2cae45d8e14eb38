"""The docking problem's shooting residual F(w) (Problems 1 and 2, eqs. 13 and 21)."""

import abc
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PyTree, Scalar

from .._problem import AbstractProblem
from .._robots import AbstractRobot
from .._targets import AbstractTarget, as_target
from ._euler_lagrange import AbstractLagrangian, EulerLagrange, SquaredSpeed, as_lagrangian
from ._scaling import Scaling, derived_scaling
from ._second_order import reduced_hessian, second_order_kind
from ._shooting import Shooting


class Unknowns(NamedTuple):
    """The parts of the unknown vector w = (q̇(0), d, e, t_f).

    `e` is empty for Problem 1.
    """

    qdot0: Float[Array, " n"]
    d: Float[Array, " m"]
    e: Float[Array, " mv"]
    t_f: Scalar


class Endpoint(NamedTuple):
    """The end of an extremal: q(t_f), q̇(t_f), t_f, the cost ∫φ dt, and solve success."""

    q_f: Float[Array, " n"]
    qdot_f: Float[Array, " n"]
    t_f: Scalar
    cost: Scalar
    ok: Bool[Array, ""]


class Trajectory(NamedTuple):
    """An extremal sampled on a time grid.

    Fields `ts` (T,), `q` (T, n), `qdot` (T, n), `r` (T, r): the end-effector vector
    f(q(t)), and `cost` (T,): the cost accumulated up to each time.
    """

    ts: Float[Array, " T"]
    q: Float[Array, "T n"]
    qdot: Float[Array, "T n"]
    r: Float[Array, "T r"]
    cost: Float[Array, " T"]


def _check_indices(name: str, indices, num_outputs: int, what: str) -> tuple[int, ...]:
    indices = tuple(int(i) for i in indices)
    for i in indices:
        if not 0 <= i < num_outputs:
            raise ValueError(
                f"{name}: {what} index {i} is out of range for an end-effector vector of "
                f"length {num_outputs}."
            )
    if len(set(indices)) != len(indices):
        raise ValueError(f"{name}: {what} indices {indices} contain repeats.")
    return indices


def _check_conditions(
    name: str, kind, match, match_velocity, num_outputs: int
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    # The terminal conditions of Problem `kind` (1: pose, 2: pose and velocity), checked:
    # `(match, match_velocity)` as index tuples; match defaults to every output and, for
    # Problem 2, match_velocity to match. `name` is "Class (Problem k)".
    if kind not in (1, 2):
        raise ValueError(f"{name.split(' ')[0]}: kind must be 1 or 2, got {kind!r}.")
    if match is None:
        match = tuple(range(num_outputs))
    match = _check_indices(name, match, num_outputs, "match")
    if kind == 1:
        if match_velocity:
            raise ValueError(
                f"{name}: match_velocity={match_velocity} given, but velocity "
                "conditions belong to Problem 2 (kind=2)."
            )
        match_velocity = ()
    elif match_velocity is None:
        match_velocity = match
    match_velocity = _check_indices(name, match_velocity, num_outputs, "match_velocity")
    if not match:
        raise ValueError(f"{name}: at least one pose component must be matched.")
    return match, match_velocity


def _rows(x: Array, indices: tuple[int, ...]) -> Array:
    # x[indices] for static indices, by slicing: an integer-array index becomes a gather,
    # which XLA's CPU backend fused with its neighbours into the slowest kernel of the
    # Jacobian of Example 1's residual.
    if not indices:
        return x[:0]
    if indices == tuple(range(indices[0], indices[-1] + 1)):
        return x[indices[0] : indices[-1] + 1]
    return jnp.stack([x[i] for i in indices])


def pose_conditions(robot, target, match, q_f, t_f, args) -> Float[Array, " m"]:
    """F(q_f, t_f) = f(q_f) − r_t(t_f) on the indices `match` (eq. 15a)."""
    return _rows(robot.forward(q_f, args) - target(t_f, args), match)


def velocity_conditions(robot, target, match_velocity, q_f, qdot_f, t_f, args):
    """G(q_f, q̇_f, t_f) = J(q_f) q̇_f − ṙ_t(t_f) on the indices `match_velocity` (eq. 15b)."""
    _, rdot = jax.jvp(lambda q: robot.forward(q, args), (q_f,), (qdot_f,))
    return _rows(rdot - target.velocity(t_f, args), match_velocity)


class ShootingProblem(AbstractProblem):
    """What the roots of a shooting residual mean (the common part of
    [`dockhomotopy.DockingProblem`][] and [`dockhomotopy.TrivialDockingProblem`][]): the
    unknowns end with t_f, and `endpoint(w, args)` is the end of the extremal from C₀ that
    w shoots. A root is admissible when t_f > 0; roots are compared in q(t_f), whose angles
    are the robot's.
    """

    robot: eqx.AbstractVar[AbstractRobot]

    @abc.abstractmethod
    def endpoint(self, w: Float[Array, " N"], args: PyTree) -> Endpoint:
        """q(t_f), q̇(t_f), t_f and the cost of the extremal that w shoots."""

    def cost(self, w: Float[Array, " N"], args: PyTree) -> Scalar:
        """The performance measure L = ∫₀^{t_f} φ dt of the extremal that w shoots.

        **Arguments:**

        - `w`: the unknowns.
        - `args`: the problem parameters.

        **Returns:**

        The cost, integrated alongside the extremal.
        """
        return self.endpoint(w, args).cost

    def final_time(self, w: Float[Array, " N"], args: PyTree) -> Scalar:
        """t_f, the last unknown."""
        del args
        return w[-1]

    def configuration(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, " n"]:
        """q(t_f), where two roots are compared (see `angles`)."""
        return self.endpoint(w, args).q_f

    @property
    def angles(self) -> tuple[bool, ...]:
        """Which coordinates of q are angles: the robot's `angles`."""
        return tuple(self.robot.angles)

    @property
    def coordinate_names(self) -> list[str]:
        """The names of q(t_f)'s entries: the robot's `coordinate_names`."""
        return list(self.robot.coordinate_names)

    @property
    def units(self) -> dict[str, str]:
        """The robot's `coordinate_units`, each coordinate's rate per second for the
        unknowns `qdot0[...]`, and "s" for t_f. The cost and the multipliers have the cost
        unit of the Lagrangian, which is not stated (for the paper's φ = q̇ᵀq̇: m²/s, a
        radian counted as a metre)."""
        units = {}
        for name, unit in zip(self.robot.coordinate_names, self.robot.coordinate_units):
            if unit:
                units[name] = unit
                if f"qdot0[{name}]" in self.unknown_names:
                    units[f"qdot0[{name}]"] = f"{unit}/s"
        units["t_f"] = "s"
        return units

    def admissible(self, w: Float[Array, " N"], args: PyTree) -> Bool[Array, ""]:
        """Whether the root moves forward in time: t_f > 0."""
        return self.final_time(w, args) > 0


class DockingProblem(ShootingProblem):
    """The paper's docking problem as a residual F(w) whose roots are the extremals.

    A robot with kinematics r = f(q) starts at q(0) = C₀ and must meet a moving target
    r_t(t) at a free final time t_f while minimising L = ∫₀^{t_f} φ(q, q̇) dt. The
    extremals solve the Euler–Lagrange equations (eq. 13a); shooting parametrises them by
    q̇(0), and the endpoint conditions become a square system F(w) = 0.

    **Problem 1** (`kind=1`, eq. 13): the matched components of the pose agree,
    F(q_f, t_f) = f(q_f) − r_t(t_f) = 0 on the indices `match` (m of them). The unknowns
    are w = (q̇(0), d, t_f), n + m + 1 of them, and the residual is, in this order,

    1. stationarity, n equations: ∂φ/∂q̇|_f − Σⱼ dⱼ ∂Fⱼ/∂q_f;
    2. terminal conditions, m equations: f(q_f) − r_t(t_f) on `match`;
    3. transversality, 1 equation: (φ − ∂φ/∂q̇ q̇)|_f − Σⱼ dⱼ ∂Fⱼ/∂t_f.

    Rows 1 and 3 are the components of g − Σⱼ dⱼ uⱼ (eqs. 7, 11, 12). Equation i is
    paired with unknown i: the fixed-point homotopy α F(w) + (1 − α)(w − a) then keeps its
    curves bounded (stationarity with q̇(0), conditions with their multipliers,
    transversality with t_f); other pairings send the curves to infinity near α = 1/2.

    **Problem 2** (`kind=2`, eqs. 15–21, soft docking): in addition the matched
    components of the velocity agree, G = J(q_f) q̇_f − ṙ_t(t_f) = 0 on the indices
    `match_velocity` (default: `match`). The unknowns are w = (q̇(0), d, e, t_f) and the
    residual is stationarity (n), F (m), G (m_v), transversality (1), where now
    g = Σⱼ dⱼ uⱼ + Σⱼ eⱼ vⱼ and vⱼ is the gradient of Hⱼ(q_f, t_f) = [J(q_f) p(q_f, t_f) −
    ṙ_t(t_f)]ⱼ (eqs. 17–19). The relation q̇_f = p(q_f, t_f) is obtained in general from
    the flow map (p₁, p₂) of eq. 16 and its forward-mode derivatives,

        ∂p/∂q_f = ∂p₂/∂q̇₀ (∂p₁/∂q̇₀)⁻¹,   ∂p/∂t_f = ∂p₂/∂t_f − ∂p/∂q_f ∂p₁/∂t_f,

    so it works for any φ, not only where p is explicit. Along the shooting family
    q̇_f = p(q_f, t_f) holds identically, so H = G there: the residual uses G for the
    velocity conditions (no inverse needed) and H only for the gradients vⱼ.

    !!! warning "Problem 2 is optimal only among extremals"

        With φ = φ(q, q̇), a motion that follows the Problem 1 extremal and changes its
        velocity in a short final interval meets the velocity conditions at a cost
        arbitrarily close to the Problem 1 optimum. So the infimum of Problem 2 over all
        motions is the Problem 1 value and is not attained; a Problem 2 root is optimal
        only among the extremals of eq. 16, whose end velocity is fixed by their endpoint.

    When m = n + 1 (Problem 1) or m + m_v = n + 1 (Problem 2) the problem is *trivial*:
    the terminal conditions alone fix (q_f, t_f); see
    [`dockhomotopy.TrivialDockingProblem`][]. The residual here is still square and
    valid there as long as the constraint gradients are independent; see
    [`dockhomotopy.terminal_rank`][] for when they are not (the paper's Example 2).

    The initial configuration C₀ is read from `args[initial_key]`, the link lengths and
    target parameters from wherever the robot and target read them, so one compiled
    residual serves many targets (vmap over `args`).

    **Fields:**

    - `robot`: the kinematics f(q).
    - `target`: the target motion r_t(t, args) (a function is wrapped).
    - `lagrangian`: the running cost φ(q, q̇, args) (a function is wrapped); default
        (`None`) φ = q̇ᵀq̇.
    - `kind`: 1 or 2.
    - `match`: indices of the pose components that must agree.
    - `match_velocity`: indices of the velocity components that must agree (Problem 2).
    - `shooting`: the integration options; default (`None`) `Shooting.straight_lines()`
        for φ = q̇ᵀq̇ and the adaptive `Shooting()` otherwise.
    - `initial_key`: the key of C₀ in `args`.
    """

    robot: AbstractRobot
    target: AbstractTarget
    lagrangian: AbstractLagrangian
    kind: int = eqx.field(static=True)
    match: tuple[int, ...] = eqx.field(static=True)
    match_velocity: tuple[int, ...] = eqx.field(static=True)
    shooting: Shooting
    initial_key: str = eqx.field(static=True)

    def __init__(
        self,
        robot: AbstractRobot,
        target,
        lagrangian=None,
        *,
        kind: int = 1,
        match=None,
        match_velocity=None,
        shooting: Shooting | None = None,
        initial_key: str = "C0",
    ):
        name = f"DockingProblem (Problem {kind})"
        n = robot.num_coordinates
        match, match_velocity = _check_conditions(
            name, kind, match, match_velocity, robot.num_outputs
        )
        m, mv = len(match), len(match_velocity)
        if kind == 1 and m > n + 1:
            raise ValueError(
                f"{name}: m = {m} terminal conditions exceed n + 1 = {n + 1} "
                f"(n = {n} coordinates and t_f); no solutions exist for m > n + 1."
            )
        if kind == 2 and m + mv > n + 1:
            raise ValueError(
                f"{name}: {m} pose and {mv} velocity conditions exceed n + 1 = {n + 1} "
                f"(n = {n} coordinates and t_f); Problem 2 needs 2m ≤ n + 1."
            )
        self.robot = robot
        self.target = as_target(target)
        self.lagrangian = as_lagrangian(SquaredSpeed() if lagrangian is None else lagrangian)
        self.kind = kind
        self.match = match
        self.match_velocity = match_velocity
        if shooting is None:
            # Straight-line extremals need no error control: one exact Euler step.
            exact = isinstance(self.lagrangian, SquaredSpeed)
            shooting = Shooting.straight_lines() if exact else Shooting()
        self.shooting = shooting
        self.initial_key = initial_key

    # ------------------------------------------------------------------ sizes, names

    @property
    def num_coordinates(self) -> int:
        """n, the number of configuration coordinates."""
        return self.robot.num_coordinates

    @property
    def num_conditions(self) -> int:
        """The number of terminal conditions, m (Problem 1) or m + m_v (Problem 2)."""
        return len(self.match) + len(self.match_velocity)

    @property
    def num_unknowns(self) -> int:
        """The length of w: n + m + 1 (Problem 1) or n + m + m_v + 1 (Problem 2)."""
        return self.num_coordinates + self.num_conditions + 1

    @property
    def is_trivial(self) -> bool:
        """Whether the terminal conditions alone fix (q_f, t_f) (m = n + 1 or 2m = n + 1)."""
        return self.num_conditions == self.num_coordinates + 1

    @property
    def unknown_names(self) -> list[str]:
        """Labels of the entries of w, e.g. `qdot0[x0]`, `d[psi]`, `e[x]`, `t_f`."""
        outputs = self.robot.output_names
        return (
            [f"qdot0[{c}]" for c in self.robot.coordinate_names]
            + [f"d[{outputs[i]}]" for i in self.match]
            + [f"e[{outputs[i]}]" for i in self.match_velocity]
            + ["t_f"]
        )

    @property
    def condition_names(self) -> list[str]:
        """Labels of the terminal conditions, `F[x]`, …, then `G[x]`, … (Problem 2)."""
        outputs = self.robot.output_names
        return [f"F[{outputs[i]}]" for i in self.match] + [
            f"G[{outputs[i]}]" for i in self.match_velocity
        ]

    def split(self, w: Float[Array, " N"]) -> Unknowns:
        """Split w into its named parts.

        **Arguments:**

        - `w`: the unknown vector, shape `(num_unknowns,)`.

        **Returns:**

        An [`dockhomotopy.Unknowns`][] `(qdot0, d, e, t_f)`.
        """
        w = jnp.asarray(w)
        if w.shape != (self.num_unknowns,):
            raise ValueError(
                f"DockingProblem (Problem {self.kind}) has {self.num_unknowns} unknowns "
                f"{self.unknown_names}; got w of shape {w.shape}."
            )
        n, m = self.num_coordinates, len(self.match)
        mv = len(self.match_velocity)
        return Unknowns(w[:n], w[n : n + m], w[n + m : n + m + mv], w[-1])

    def join(self, qdot0, d, e, t_f) -> Float[Array, " N"]:
        """The inverse of [`dockhomotopy.DockingProblem.split`][]."""
        return jnp.concatenate(
            [jnp.ravel(qdot0), jnp.ravel(d), jnp.ravel(e), jnp.reshape(t_f, (1,))]
        )

    def default_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The box anchors are drawn from: q̇(0), d, e in [−1, 1], t_f in [0.5, 3].

        **Returns:**

        `(low, high)`, float64 NumPy arrays of shape `(num_unknowns,)`.
        """
        low = -np.ones(self.num_unknowns)
        high = np.ones(self.num_unknowns)
        low[-1], high[-1] = 0.5, 3.0
        return low, high

    def scaling(self, args: PyTree) -> Scaling:
        """The units of the unknowns and equations, from the problem's own data.

        See [`dockhomotopy.Scaling`][] and `characteristic_scales`: length from the target's
        initial offset, speed from the target's speed, time = length / speed, cost = φ at
        that speed. Pass the result (or a `Scaling` of your own) to `dh.solve(scaling=...)`.

        **Arguments:**

        - `args`: the problem parameters (concrete arrays; evaluated outside jit).

        **Returns:**

        A [`dockhomotopy.Scaling`][] with vectors of shape `(num_unknowns,)`.
        """
        return derived_scaling(self, args)

    def scaled_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The anchor box in scaled units: q̇(0) in [−1, 1], the multipliers d, e in
        [−0.1, 0.1] and t_f in [0.3, 1.75] (in units of the time scale τ).

        Multipliers anchored near zero (a start that pushes on no condition) reached interior
        roots from more anchors: on Examples 2 and 3 (1024 anchors, bounded homotopy) 52% and
        60% with [−0.1, 0.1], against 44% and 51% with [−1, 1], every other anchor ending at
        a bound (see benchmarks/README.md).

        **Returns:**

        `(low, high)`, float64 NumPy arrays of shape `(num_unknowns,)`.
        """
        n = self.num_coordinates
        low = -np.ones(self.num_unknowns)
        high = np.ones(self.num_unknowns)
        low[n:-1], high[n:-1] = -0.1, 0.1
        low[-1], high[-1] = 0.3, 1.75
        return low, high

    # ------------------------------------------------------------------ building blocks

    @property
    def euler_lagrange(self) -> EulerLagrange:
        return EulerLagrange(self.lagrangian)

    def initial_configuration(self, args: PyTree) -> Float[Array, " n"]:
        """C₀ from `args`, checked for shape."""
        c0 = jnp.asarray(args[self.initial_key])
        if c0.shape != (self.num_coordinates,):
            raise ValueError(
                f"DockingProblem (Problem {self.kind}): C0 = args[{self.initial_key!r}] must "
                f"have shape ({self.num_coordinates},), got {c0.shape}."
            )
        return c0

    def flow(self, qdot0: Float[Array, " n"], t_f: Scalar, args: PyTree) -> Endpoint:
        """The end of the extremal q(0) = C₀, q̇(0) = `qdot0` at time `t_f` (eq. 16)."""
        c0 = self.initial_configuration(args)
        q_f, qdot_f, cost, ok = self.shooting.flow(self.euler_lagrange, c0, qdot0, t_f, args)
        return Endpoint(q_f, qdot_f, t_f, cost, ok)

    def pose_conditions(self, q_f, t_f, args) -> Float[Array, " m"]:
        """F(q_f, t_f) = f(q_f) − r_t(t_f) on `match` (eq. 15a)."""
        return pose_conditions(self.robot, self.target, self.match, q_f, t_f, args)

    def velocity_conditions(self, q_f, qdot_f, t_f, args) -> Float[Array, " mv"]:
        """G(q_f, q̇_f, t_f) = J(q_f) q̇_f − ṙ_t(t_f) on `match_velocity` (eq. 15b)."""
        return velocity_conditions(
            self.robot, self.target, self.match_velocity, q_f, qdot_f, t_f, args
        )

    def _flow_with_derivatives(self, qdot0, t_f, args):
        # The flow map and its n + 1 directional derivatives (the shooting's own JVP rule
        # makes their second derivatives cheap under the tracker's Jacobian).
        n = self.num_coordinates
        c0 = self.initial_configuration(args)
        y_f, jac, ok = self.shooting.flow_derivatives(self.euler_lagrange, c0, qdot0, t_f, args)
        end = Endpoint(y_f[:n], y_f[n : 2 * n], t_f, y_f[2 * n], ok)
        return end, jac[:n], jac[n : 2 * n]

    def _gradients(self, end: Endpoint, dp1, dp2, args):
        # u_j (eq. 11) and, for Problem 2, v_j (eq. 19) as rows, in (q_f, t_f) coordinates.
        # ∇F = [J(q_f), −ṙ_t(t_f)] on the matched rows (the robot may give J in closed form).
        jac = self.robot.jacobian(end.q_f, args)
        u = jnp.concatenate([jac, -self.target.velocity(end.t_f, args)[:, None]], axis=1)
        return _rows(u, self.match), self._velocity_gradients(end, dp1, dp2, args)

    def _velocity_gradients(self, end: Endpoint, dp1, dp2, args):
        # v_j = ∇H_j (eq. 19) as rows, in (q_f, t_f) coordinates; none for Problem 1.
        n = self.num_coordinates
        if not self.match_velocity:
            return jnp.zeros((0, n + 1), end.q_f.dtype)
        a, b = dp1[:, :n], dp1[:, n]
        c, cdot = dp2[:, :n], dp2[:, n]
        # ∂p/∂q_f = C A⁻¹ and ∂p/∂t_f = ċ − (∂p/∂q_f) b: the implicit relation of eq. 17.
        dp_dq = jnp.linalg.solve(a.T, c.T).T
        dp_dt = cdot - dp_dq @ b

        def h(x_):
            # H(q_f, t_f) with p replaced by its first-order expansion at the endpoint:
            # the same value and gradient as the implicit p, which is all v_j needs.
            dq, dt = x_[:n] - end.q_f, x_[n] - end.t_f
            p = end.qdot_f + dp_dq @ dq + dp_dt * dt
            return self.velocity_conditions(x_[:n], p, x_[n], args)

        return jax.jacfwd(h)(jnp.concatenate([end.q_f, jnp.reshape(end.t_f, (1,))]))

    def constraint_gradients(
        self, qdot0: Float[Array, " n"], t_f: Scalar, args: PyTree
    ) -> tuple[Float[Array, "m n+1"], Float[Array, "mv n+1"]]:
        """The gradient vectors of the terminal hypersurfaces at the extremal's end.

        **Arguments:**

        - `qdot0`: the initial velocity of the extremal.
        - `t_f`: its final time.
        - `args`: the problem parameters.

        **Returns:**

        `(u, v)`: the rows uⱼ = ∇F_j (eq. 11) and vⱼ = ∇H_j (eq. 19), gradients in
        (q_f, t_f); `v` has no rows for Problem 1.
        """
        end, dp1, dp2 = self._flow_with_derivatives(qdot0, t_f, args)
        return self._gradients(end, dp1, dp2, args)

    # ------------------------------------------------------------------ the residual

    def residual(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, " N"]:
        """The shooting residual F(w) (eqs. 13 and 21), in the order paired with w.

        **Arguments:**

        - `w`: the unknowns (q̇(0), d, [e,] t_f), shape `(num_unknowns,)`.
        - `args`: the problem parameters (C₀, link lengths, target parameters, …).

        **Returns:**

        F(w), the same shape as `w`: [stationarity (n), F (m), G (m_v, Problem 2),
        transversality (1)]. NaN everywhere if the ODE solve failed.
        """
        qdot0, d, e, t_f = self.split(w)
        n = self.num_coordinates
        # Σ dⱼ uⱼ as the pull-back of d through F(q_f, t_f) (a VJP): under the tracker's
        # forward-mode Jacobian that differentiates to n + 1 numbers per direction, where
        # u itself (m x (n + 1)) would take m times as many (measured: the Jacobian of
        # Example 1's residual went from 1.3 to 1.0 us per lane on one core).
        if self.match_velocity:
            end, dp1, dp2 = self._flow_with_derivatives(qdot0, t_f, args)
            combination = self._velocity_gradients(end, dp1, dp2, args).T @ e
        else:
            end = self.flow(qdot0, t_f, args)
            combination = 0.0
        x_f = jnp.concatenate([end.q_f, jnp.reshape(end.t_f, (1,))])
        _, pull_back = jax.vjp(lambda x: self.pose_conditions(x[:n], x[n], args), x_f)
        combination = combination + pull_back(d)[0]
        momentum, hamiltonian_term = self.euler_lagrange.endpoint_terms(end.q_f, end.qdot_f, args)
        parts = [
            momentum - combination[:n],
            self.pose_conditions(end.q_f, t_f, args),
            self.velocity_conditions(end.q_f, end.qdot_f, t_f, args),
            jnp.reshape(hamiltonian_term - combination[n], (1,)),
        ]
        out = jnp.concatenate(parts)
        return jnp.where(end.ok, out, jnp.nan)

    # ------------------------------------------------------------------ solutions

    def endpoint(self, w: Float[Array, " N"], args: PyTree) -> Endpoint:
        """q(t_f), q̇(t_f), t_f and the cost of the extremal that w shoots."""
        unknowns = self.split(w)
        return self.flow(unknowns.qdot0, unknowns.t_f, args)

    def extremal_trajectory(
        self, qdot0: Float[Array, " n"], t_f: Scalar, args: PyTree, ts: Float[Array, " T"]
    ) -> Trajectory:
        """The extremal q(0) = C₀, q̇(0) = `qdot0`, sampled at times `ts` ⊂ [0, t_f]."""
        c0 = self.initial_configuration(args)
        q, qdot, cost = self.shooting.trajectory(self.euler_lagrange, c0, qdot0, t_f, args, ts)
        r = jax.vmap(lambda q_: self.robot.forward(q_, args))(q)
        return Trajectory(jnp.asarray(ts), q, qdot, r, cost)

    def trajectory(
        self, w: Float[Array, " N"], args: PyTree, ts: Float[Array, " T"] | int = 101
    ) -> Trajectory:
        """The extremal that w shoots, on a time grid.

        **Arguments:**

        - `w`: the unknowns.
        - `args`: the problem parameters.
        - `ts`: physical times in [0, t_f], or a number of equally spaced times.

        **Returns:**

        A [`dockhomotopy.Trajectory`][]: q(t), q̇(t), the end-effector path f(q(t)) and
        the accumulated cost at each time.
        """
        unknowns = self.split(w)
        if isinstance(ts, int):
            ts = jnp.linspace(0.0, 1.0, ts) * unknowns.t_f
        return self.extremal_trajectory(unknowns.qdot0, unknowns.t_f, args, ts)

    @property
    def default_homotopy(self) -> str:
        """The bounded map for Problem 2 (under the paper's map most of its curves run off to
        roots at infinity), the fixed-point map (the paper's eq. 24) for Problem 1."""
        return "bounded" if self.kind == 2 else "fixed-point"

    @property
    def default_scaling(self) -> bool:
        """Problem 2 is tracked in its own units (`scaling(args)`), Problem 1 unscaled."""
        return self.kind == 2

    @property
    def tracking_lanes(self) -> str:
        """ "sequential" for Problem 2 where its shooting forms the flow's second
        derivatives lane by lane (`Shooting.sequential(2)`: an adaptive integration on a
        CPU, by default): a lane's Jacobian then costs tens of milliseconds, and differs
        from lane to lane. Else "vectorised"."""
        problem2 = bool(self.match_velocity)
        return "sequential" if problem2 and self.shooting.sequential(2) else "vectorised"

    def for_tracking(self) -> "DockingProblem":
        """This problem with the cheaper integration `Shooting.for_tracking()` (itself
        where that is the same: fixed steps, or no `tracking_tol`)."""
        shooting = self.shooting.for_tracking()
        if shooting is self.shooting:
            return self
        return eqx.tree_at(lambda p: p.shooting, self, shooting)

    def reduced_hessian(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, "k k"]:
        """The Hessian of the cost on the terminal-constraint set at a root w: see
        `dockhomotopy._ocp._second_order.reduced_hessian`.

        **Arguments:**

        - `w`: a root of the residual.
        - `args`: the problem parameters.

        **Returns:**

        The reduced Hessian, k × k with k = n + 1 − (number of conditions) (assuming
        independent conditions).
        """
        return reduced_hessian(self, w, args)

    def classify(self, w: Float[Array, " N"], args: PyTree, rtol: float = 1e-7) -> str:
        """Whether a root is a minimum, a maximum or a saddle of the cost on the constraint set.

        Uses the eigenvalues of [`dockhomotopy.DockingProblem.reduced_hessian`][]. The
        answer is about extremals from C₀ (a finite-dimensional reduction): for convex φ
        such as q̇ᵀq̇ each extremal is the cheapest motion to its own endpoint, so a
        "minimum" here is a local minimum of the docking problem.

        **Arguments:**

        - `w`: a root of the residual (not under jit: the answer is a string).
        - `args`: the problem parameters.
        - `rtol`: eigenvalues below `rtol` times the largest in magnitude count as zero.

        **Returns:**

        `"minimum"`, `"maximum"`, `"saddle"` or `"degenerate"` (a zero eigenvalue and no
        sign change).
        """
        return second_order_kind(np.asarray(_reduced_hessian(self, jnp.asarray(w), args)), rtol)


@eqx.filter_jit
def _reduced_hessian(problem: DockingProblem, w, args):
    # Compiled once per problem structure, so classifying many roots costs one trace.
    return problem.reduced_hessian(w, args)
