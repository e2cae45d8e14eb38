"""Docking with a running cost of accelerations φ(q, q̇, q̈): the shooting residual of the
second-order problem (Problems 1 and 2 on the state (q, q̇, q̈, q⃛))."""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree, Scalar

from .._robots import AbstractRobot
from .._targets import AbstractTarget, as_target
from ._euler_poisson import (
    AbstractAccelerationLagrangian,
    EulerPoisson,
    PoissonState,
    SpeedAccelerationMix,
    as_acceleration_lagrangian,
    poisson_flow,
)
from ._problem import (
    DockingProblem,
    Endpoint,
    ShootingProblem,
    Trajectory,
    _check_conditions,
    pose_conditions,
    velocity_conditions,
)
from ._scaling import Scaling, characteristic_scales
from ._second_order import constrained_hessian, second_order_kind
from ._shooting import Shooting

MULTIPLIER_BOX = 0.1


class SoftUnknowns(NamedTuple):
    """The parts of the unknown vector w = (q_f, q̇_f, d, e, t_f); `e` is empty for
    Problem 1."""

    q_f: Float[Array, " n"]
    qdot_f: Float[Array, " n"]
    d: Float[Array, " m"]
    e: Float[Array, " mv"]
    t_f: Scalar


class SoftDockingProblem(ShootingProblem):
    """Docking with a running cost of accelerations, L = ∫₀^{t_f} φ(q, q̇, q̈) dt, as a
    residual F(w) whose roots are the extremals.

    The robot starts at q(0) = C₀ with velocity q̇(0) = V₀ (at rest by default, as in the
    paper's examples), and must meet the target at a free t_f. The extremals solve the
    Euler–Poisson equations ([`dockhomotopy.EulerPoisson`][]). The natural conditions at t_f
    (derived in `docs/formulation.md`, "Soft docking with accelerations") give the momenta
    p₂ = ∂φ/∂q̈ = Σₖ eₖ ∇_q̇Kₖ and p₁ = ∂φ/∂q̇ − d/dt ∂φ/∂q̈ = Σⱼ dⱼ ∇_qFⱼ + Σₖ eₖ ∇_qKₖ, so
    the shooting runs **from the end**: the unknowns are w = (q_f, q̇_f, d, e, t_f),
    2n + m + m_v + 1 of them; the end state (q_f, q̇_f, q̈_f, q⃛_f) follows from them, and the
    extremal is followed back to t = 0. The residual is, in the order paired with w,

    1. q(0) − C₀, n equations;
    2. q̇(0) − V₀, n equations;
    3. the pose conditions F = f(q_f) − r_t(t_f) on `match`, m equations;
    4. Problem 2 only: the velocity conditions K = J(q_f) q̇_f − ṙ_t(t_f) on
       `match_velocity`, m_v equations;
    5. transversality, −H − Σⱼ dⱼ ∂Fⱼ/∂t_f − Σₖ eₖ ∂Kₖ/∂t_f = 0 with
       H = p₁·q̇ + p₂·q̈ − φ at t_f, 1 equation.

    As c₂ → 0 in φ = c₁q̇ᵀq̇ + c₂q̈ᵀq̈, p₂ → 0 and p₁ → ∂φ/∂q̇: the natural conditions and
    transversality become those of [`dockhomotopy.DockingProblem`][]'s Problem 1. Here q̇_f
    is free of q_f, so the velocity conditions are conditions on the end point (no flow-map
    derivatives as in the first-order Problem 2) and Problem 2 is a genuine optimum:
    changing the velocity costs ∫ c₂ q̈ᵀq̈ dt > 0. Any m + m_v ≤ 2n + 1 conditions are
    allowed (the paper's Example 2 with all six).

    **Fields:**

    - `robot`, `target`: as for `DockingProblem` (a target function is wrapped).
    - `lagrangian`: φ(q, q̇, q̈, args), an [`dockhomotopy.AbstractAccelerationLagrangian`][]
        or a function; default `SpeedAccelerationMix()`, φ = q̇ᵀq̇ + q̈ᵀq̈.
    - `kind`: 1 (pose) or 2 (pose and velocity).
    - `match`, `match_velocity`: as for `DockingProblem` (`match_velocity` defaults to
        `match` for Problem 2).
    - `shooting`: the integration options for a Lagrangian without a closed-form flow;
        default the adaptive `Shooting()`.
    - `initial_key`: the key of C₀ in `args`; `initial_velocity_key`: of V₀ (absent from
        `args`: V₀ = 0).
    """

    robot: AbstractRobot
    target: AbstractTarget
    lagrangian: AbstractAccelerationLagrangian
    kind: int = eqx.field(static=True)
    match: tuple[int, ...] = eqx.field(static=True)
    match_velocity: tuple[int, ...] = eqx.field(static=True)
    shooting: Shooting
    initial_key: str = eqx.field(static=True)
    initial_velocity_key: str = eqx.field(static=True)

    def __init__(
        self,
        robot: AbstractRobot,
        target,
        lagrangian=None,
        *,
        kind: int = 2,
        match=None,
        match_velocity=None,
        shooting: Shooting | None = None,
        initial_key: str = "C0",
        initial_velocity_key: str = "C0dot",
    ):
        name = f"SoftDockingProblem (Problem {kind})"
        n = robot.num_coordinates
        match, match_velocity = _check_conditions(
            name, kind, match, match_velocity, robot.num_outputs
        )
        if len(match) + len(match_velocity) > 2 * n + 1:
            raise ValueError(
                f"{name}: {len(match) + len(match_velocity)} conditions exceed 2n + 1 = "
                f"{2 * n + 1} (q_f, q̇_f and t_f)."
            )
        self.robot = robot
        self.target = as_target(target)
        self.lagrangian = as_acceleration_lagrangian(
            SpeedAccelerationMix() if lagrangian is None else lagrangian
        )
        self.kind = kind
        self.match = match
        self.match_velocity = match_velocity
        self.shooting = Shooting() if shooting is None else shooting
        self.initial_key = initial_key
        self.initial_velocity_key = initial_velocity_key

    # ------------------------------------------------------------------ sizes, names

    @property
    def num_coordinates(self) -> int:
        """n, the number of configuration coordinates."""
        return self.robot.num_coordinates

    @property
    def num_conditions(self) -> int:
        """m + m_v, the number of terminal conditions."""
        return len(self.match) + len(self.match_velocity)

    @property
    def num_unknowns(self) -> int:
        """The length of w: 2n + m + m_v + 1."""
        return 2 * self.num_coordinates + self.num_conditions + 1

    @property
    def unknown_names(self) -> list[str]:
        """Labels of w's entries, e.g. `q_f[x0]`, `qdot_f[x0]`, `d[psi]`, `e[x]`, `t_f`."""
        coords, outputs = self.robot.coordinate_names, self.robot.output_names
        return (
            [f"q_f[{c}]" for c in coords]
            + [f"qdot_f[{c}]" for c in coords]
            + [f"d[{outputs[i]}]" for i in self.match]
            + [f"e[{outputs[i]}]" for i in self.match_velocity]
            + ["t_f"]
        )

    @property
    def units(self) -> dict[str, str]:
        """The robot's coordinate units for q_f, per second for q̇_f, "s" for t_f."""
        units = {"t_f": "s"}
        for name, unit in zip(self.robot.coordinate_names, self.robot.coordinate_units):
            if unit:
                units.update({name: unit, f"q_f[{name}]": unit, f"qdot_f[{name}]": f"{unit}/s"})
        return units

    def split(self, w: Float[Array, " N"]) -> SoftUnknowns:
        """Split w, shape `(num_unknowns,)`, into a [`dockhomotopy.SoftUnknowns`][]."""
        w = jnp.asarray(w)
        if w.shape != (self.num_unknowns,):
            raise ValueError(
                f"SoftDockingProblem (Problem {self.kind}) has {self.num_unknowns} unknowns "
                f"{self.unknown_names}; got w of shape {w.shape}."
            )
        n, m, mv = self.num_coordinates, len(self.match), len(self.match_velocity)
        return SoftUnknowns(
            w[:n], w[n : 2 * n], w[2 * n : 2 * n + m], w[2 * n + m : 2 * n + m + mv], w[-1]
        )

    def join(self, q_f, qdot_f, d, e, t_f) -> Float[Array, " N"]:
        """The inverse of [`dockhomotopy.SoftDockingProblem.split`][]."""
        parts = [q_f, qdot_f, d, e, jnp.reshape(t_f, (1,))]
        return jnp.concatenate([jnp.ravel(jnp.asarray(p, jnp.float64)) for p in parts])

    def default_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The unscaled box: every unknown in [−1, 1] but t_f in [0.5, 3].

        **Returns:** `(low, high)`, float64 NumPy arrays of shape `(num_unknowns,)`.
        """
        low, high = -np.ones(self.num_unknowns), np.ones(self.num_unknowns)
        low[-1], high[-1] = 0.5, 3.0
        return low, high

    def scaled_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The box in scaled units (the default: `default_scaling` is True): q_f and q̇_f
        in [−1, 1], the multipliers in [−MULTIPLIER_BOX, MULTIPLIER_BOX], t_f in
        [0.3, 1.75] time scales.

        **Returns:** `(low, high)`, float64 NumPy arrays of shape `(num_unknowns,)`.
        """
        n = self.num_coordinates
        low, high = -np.ones(self.num_unknowns), np.ones(self.num_unknowns)
        low[2 * n : -1], high[2 * n : -1] = -MULTIPLIER_BOX, MULTIPLIER_BOX
        low[-1], high[-1] = 0.3, 1.75
        return low, high

    @property
    def default_homotopy(self) -> str:
        """The paper's fixed-point map (eq. 24)."""
        return "fixed-point"

    @property
    def default_scaling(self) -> bool:
        """Tracked in the problem's own units (`scaling(args)`), both kinds."""
        return True

    def first_order_analogue(self) -> DockingProblem:
        """The `DockingProblem` with φ = q̇ᵀq̇ and the same robot, target and pose match
        (Problem 1): the c₂ → 0 limit of Problem 1, and where the scales come from."""
        return DockingProblem(
            self.robot, self.target, kind=1, match=self.match, initial_key=self.initial_key
        )

    def scaling(self, args: PyTree) -> Scaling:
        """The units of unknowns and equations, from the problem's own data.

        Length ℓ, speed V and time τ = ℓ/V as `dockhomotopy.characteristic_scales`; the cost
        rate Φ = φ(C₀, u, u/τ) for every coordinate moving alike at the target's speed
        (|u| = ‖ṙ_t(0)‖ on the matched components). Unknowns: q_f in ℓ (a radian counted
        as a metre, as φ counts it), q̇_f in V, d in Φ/(2V), e in Φτ/(2V), t_f in τ.
        Equations: q(0) − C₀ in ℓ, q̇(0) − V₀ in V, F in ℓ, K in V, transversality in Φ.

        **Arguments:** `args`, concrete (evaluated outside jit).

        **Returns:** a [`dockhomotopy.Scaling`][] of vectors of shape `(num_unknowns,)`.
        """
        scales = characteristic_scales(self.first_order_analogue(), args)
        length, speed, time = scales["length"], scales["speed"], scales["time"]
        n, m, mv = self.num_coordinates, len(self.match), len(self.match_velocity)
        c0 = self.initial_configuration(args)
        velocity = np.asarray(self.target.velocity(0.0, args))[list(self.match)]
        norm = max(float(np.linalg.norm(velocity)), speed)
        qdot = jnp.full((n,), norm / np.sqrt(n))
        cost = max(abs(float(self.lagrangian(c0, qdot, qdot / time, args))), 1e-12)
        # Each coordinate in the unit that moves the end effector by ℓ: ℓ/|Jᵢ(C₀)| (|Jᵢ| its
        # column's norm in the matched Jacobian, its lever), so an angle on a 10 m link
        # counts in radians and the base in metres.
        jac = np.asarray(self.robot.jacobian(c0, args))[list(self.match)]
        lever = np.maximum(np.linalg.norm(jac, axis=0), 1e-6 * length)
        head = np.concatenate([length / lever, speed / lever])
        # The multipliers act on those coordinates through ∇F = J and on the equations
        # measured in them: twice the lever, hence |J|²_max.
        multiplier = cost / (2.0 * speed * float(np.max(lever)) ** 2)
        unknowns = np.concatenate(
            [head, np.full(m, multiplier), np.full(mv, multiplier * time), [time]]
        )
        equations = np.concatenate([head, np.full(m, length), np.full(mv, speed), [cost]])
        return Scaling(
            jnp.asarray(unknowns),
            jnp.asarray(equations),
            length=length,
            time=time,
            speed=speed,
            cost=cost,
        )

    # ------------------------------------------------------------------ building blocks

    @property
    def euler_poisson(self) -> EulerPoisson:
        return EulerPoisson(self.lagrangian)

    def initial_configuration(self, args: PyTree) -> Float[Array, " n"]:
        """C₀ from `args`, checked for shape."""
        c0 = jnp.asarray(args[self.initial_key])
        if c0.shape != (self.num_coordinates,):
            raise ValueError(
                f"SoftDockingProblem: C0 = args[{self.initial_key!r}] must have shape "
                f"({self.num_coordinates},), got {c0.shape}."
            )
        return c0

    def initial_velocity(self, args: PyTree) -> Float[Array, " n"]:
        """V₀ = `args[initial_velocity_key]`, or zero (at rest) when `args` has no such key."""
        c0 = self.initial_configuration(args)
        if self.initial_velocity_key not in args:
            return jnp.zeros_like(c0)
        v0 = jnp.asarray(args[self.initial_velocity_key])
        if v0.shape != c0.shape:
            raise ValueError(
                f"SoftDockingProblem: args[{self.initial_velocity_key!r}] must have shape "
                f"{c0.shape}, got {v0.shape}."
            )
        return v0

    def state_at(self, qddot0, qdddot0, t: Scalar, args: PyTree):
        """The extremal from (C₀, V₀, q̈(0), q⃛(0)) at time t: a `PoissonState` and `ok`."""
        c0, v0 = self.initial_configuration(args), self.initial_velocity(args)
        return poisson_flow(self.shooting, self.euler_poisson, c0, v0, qddot0, qdddot0, t, args)

    def conditions(self, q_f, qdot_f, t_f, args) -> Float[Array, " m+mv"]:
        """The terminal conditions (F on `match`, then K on `match_velocity`)."""
        return jnp.concatenate(
            [
                pose_conditions(self.robot, self.target, self.match, q_f, t_f, args),
                velocity_conditions(
                    self.robot, self.target, self.match_velocity, q_f, qdot_f, t_f, args
                ),
            ]
        )

    def final_state(self, w: Float[Array, " N"], args: PyTree):
        """The state at t_f that w names, with the momenta the natural conditions give.

        **Returns:** `(state, values, g_t, (p1, p2))`: the `PoissonState` at t_f (its cost
        0), the terminal conditions' values, Σ dⱼ∂Fⱼ/∂t_f + Σ eₖ∂Kₖ/∂t_f, and the momenta
        p₁ = Σ dⱼ∇_qFⱼ + Σ eₖ∇_qKₖ, p₂ = Σ eₖ∇_q̇Kₖ.
        """
        u = self.split(w)
        # The multipliers' combinations as one pull-back (a VJP) of (d, e).
        values, pull_back = jax.vjp(
            lambda q, qd, t: self.conditions(q, qd, t, args), u.q_f, u.qdot_f, u.t_f
        )
        p1, p2, g_t = pull_back(jnp.concatenate([u.d, u.e]))
        qddot, qdddot = self.euler_poisson.from_momenta(u.q_f, u.qdot_f, p1, p2, args)
        state = PoissonState(u.q_f, u.qdot_f, qddot, qdddot, jnp.zeros((), w.dtype))
        return state, values, g_t, (p1, p2)

    def start(self, w: Float[Array, " N"], args: PyTree):
        """The extremal through the final state of w, followed back to t = 0: its
        `PoissonState` there (with cost −∫₀^{t_f} φ dt) and `ok`."""
        end, _, _, _ = self.final_state(w, args)
        t_f = self.split(w).t_f
        return poisson_flow(
            self.shooting, self.euler_poisson, end.q, end.qdot, end.qddot, end.qdddot, -t_f, args
        )

    # ------------------------------------------------------------------ the residual

    def residual(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, " N"]:
        """The shooting residual F(w) in the order paired with w (see the class docstring).

        **Arguments:**

        - `w`: the unknowns (q_f, q̇_f, d, [e,] t_f), shape `(num_unknowns,)`.
        - `args`: the problem parameters (C₀, link lengths, target parameters, …).

        **Returns:**

        F(w), the same shape as `w`; NaN everywhere if the extremal could not be computed.
        """
        end, values, g_t, (p1, p2) = self.final_state(w, args)
        first, ok = self.start(w, args)
        phi = self.lagrangian(end.q, end.qdot, end.qddot, args)
        hamiltonian = p1 @ end.qdot + p2 @ end.qddot - phi
        out = jnp.concatenate(
            [
                first.q - self.initial_configuration(args),
                first.qdot - self.initial_velocity(args),
                values,
                jnp.reshape(-hamiltonian - g_t, (1,)),
            ]
        )
        return jnp.where(ok, out, jnp.nan)

    # ------------------------------------------------------------------ solutions

    def endpoint(self, w: Float[Array, " N"], args: PyTree) -> Endpoint:
        """q(t_f), q̇(t_f), t_f and the cost of the extremal that w shoots."""
        u = self.split(w)
        first, ok = self.start(w, args)
        return Endpoint(u.q_f, u.qdot_f, u.t_f, -first.cost, ok)

    def initial_unknowns(self, w: Float[Array, " N"], args: PyTree):
        """(q̈(0), q⃛(0)) of the extremal that w shoots: its forward-shooting parameters."""
        first, _ = self.start(w, args)
        return first.qddot, first.qdddot

    def states(self, w: Float[Array, " N"], args: PyTree, ts) -> PoissonState:
        """The `PoissonState` of the extremal that w shoots at each time of `ts` (T,), in
        [0, t_f], its cost the cost accumulated from t = 0."""
        ts = jnp.asarray(ts, jnp.float64)
        qddot0, qdddot0 = self.initial_unknowns(w, args)
        c0, v0 = self.initial_configuration(args), self.initial_velocity(args)
        if self.lagrangian.closed_form_flow(c0, v0, qddot0, qdddot0, ts[-1], args) is not None:
            return jax.vmap(lambda t: self.state_at(qddot0, qdddot0, t, args)[0])(ts)
        t_f = self.split(w).t_f
        y0 = (c0, v0, qddot0, qdddot0, jnp.zeros((), ts.dtype))
        y, _ = self.shooting.integrate(self.euler_poisson, y0, t_f, args, ts=ts)
        return PoissonState(*y)

    def trajectory(
        self, w: Float[Array, " N"], args: PyTree, ts: Float[Array, " T"] | int = 101
    ) -> Trajectory:
        """The extremal that w shoots, on a time grid (physical times in [0, t_f], or a
        number of equally spaced times): a [`dockhomotopy.Trajectory`][]."""
        t_f = self.split(w).t_f
        if isinstance(ts, int):
            ts = jnp.linspace(0.0, 1.0, ts) * t_f
        s = self.states(w, args, ts)
        r = jax.vmap(lambda q_: self.robot.forward(q_, args))(s.q)
        return Trajectory(jnp.asarray(ts), s.q, s.qdot, r, s.cost)

    def reduced_hessian(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, "k k"]:
        """The Hessian of the cost on the terminal-constraint set at a root, over the
        extremals from (C₀, V₀) parametrised by z = (q̈(0), q⃛(0), t_f): (k, k) with
        k = 2n + 1 − m − m_v."""
        u = self.split(w)
        n = self.num_coordinates
        qddot0, qdddot0 = self.initial_unknowns(w, args)
        z = jnp.concatenate([qddot0, qdddot0, jnp.reshape(u.t_f, (1,))])

        def constraints(z_):
            end, _ = self.state_at(z_[:n], z_[n : 2 * n], z_[-1], args)
            return self.conditions(end.q, end.qdot, z_[-1], args)

        cost = lambda z_: self.state_at(z_[:n], z_[n : 2 * n], z_[-1], args)[0].cost
        return constrained_hessian(cost, constraints, z, jnp.concatenate([u.d, u.e]))

    def classify(self, w: Float[Array, " N"], args: PyTree, rtol: float = 1e-7) -> str:
        """ "minimum", "maximum", "saddle" or "degenerate" from the reduced Hessian's
        eigenvalues. For a φ convex in (q̇, q̈) and free of q, as the mix, each extremal is
        the cheapest motion to its own (q_f, q̇_f, t_f), so "minimum" is a local minimum of
        the docking problem."""
        return second_order_kind(np.asarray(_reduced_hessian(self, jnp.asarray(w), args)), rtol)


@eqx.filter_jit
def _reduced_hessian(problem: SoftDockingProblem, w, args):
    return problem.reduced_hessian(w, args)
