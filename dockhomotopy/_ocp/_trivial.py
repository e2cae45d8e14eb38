"""The trivial cases m = n + 1 and 2m = n + 1: the terminal conditions alone fix (q_f, t_f)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, PyTree

from ._problem import DockingProblem, Endpoint, ShootingProblem, Trajectory
from ._rank import TerminalRank, terminal_rank


class TrivialDockingProblem(ShootingProblem):
    """A docking problem whose terminal conditions form a square system (eq. 8).

    When m = n + 1 (Problem 1) or m + m_v = n + 1 (Problem 2), the conditions
    F(q_f, t_f) = 0 (and H(q_f, t_f) = 0) are n + 1 equations in the n + 1 unknowns
    (q_f, t_f); the paper solves them, then the standard two-point boundary value
    problem q(0) = C₀, q(t_f) = q_f. Shooting does both at once: parametrise the
    extremals from C₀ by z = (q̇(0), t_f), so that the map z ↦ (q_f, t_f) = (p₁(z), t_f) is
    the boundary value problem and G = H along the family, and solve

        [F(p₁(z), t_f); G(p₁(z), p₂(z), t_f)] = 0

    for z. No multipliers are needed. The square system is regular only where the
    conditions are independent: see [`dockhomotopy.terminal_rank`][].

    **Fields:**

    - `problem`: a [`dockhomotopy.DockingProblem`][] with `is_trivial` true.
    """

    problem: DockingProblem

    def __check_init__(self):
        if not self.problem.is_trivial:
            n = self.problem.num_coordinates
            raise ValueError(
                f"TrivialDockingProblem: the problem has {self.problem.num_conditions} "
                f"terminal conditions, not n + 1 = {n + 1}; use DockingProblem.residual."
            )

    @property
    def robot(self):
        """The problem's robot."""
        return self.problem.robot

    @property
    def num_unknowns(self) -> int:
        """n + 1: q̇(0) and t_f."""
        return self.problem.num_coordinates + 1

    @property
    def unknown_names(self) -> list[str]:
        return [f"qdot0[{c}]" for c in self.problem.robot.coordinate_names] + ["t_f"]

    def default_anchor_box(self) -> tuple[np.ndarray, np.ndarray]:
        """q̇(0) in [−1, 1], t_f in [0.5, 3]."""
        low, high = -np.ones(self.num_unknowns), np.ones(self.num_unknowns)
        low[-1], high[-1] = 0.5, 3.0
        return low, high

    def endpoint(self, z: Float[Array, " n+1"], args: PyTree) -> Endpoint:
        """The end of the extremal z = (q̇(0), t_f)."""
        return self.problem.flow(z[:-1], z[-1], args)

    def residual(self, z: Float[Array, " n+1"], args: PyTree) -> Float[Array, " n+1"]:
        """The terminal conditions on the extremal z = (q̇(0), t_f).

        **Arguments:**

        - `z`: the initial velocity and final time, shape `(n + 1,)`.
        - `args`: the problem parameters.

        **Returns:**

        [F (m); G (m_v)], shape `(n + 1,)`; NaN if the ODE solve failed.
        """
        end = self.endpoint(z, args)
        problem = self.problem
        out = jnp.concatenate(
            [
                problem.pose_conditions(end.q_f, end.t_f, args),
                problem.velocity_conditions(end.q_f, end.qdot_f, end.t_f, args),
            ]
        )
        return jnp.where(end.ok, out, jnp.nan)

    def solve(
        self,
        starts: Float[Array, "S n+1"],
        args: PyTree,
        rtol: float = 1e-12,
        atol: float = 1e-12,
        max_steps: int = 200,
    ) -> tuple[Float[Array, "S n+1"], Float[Array, " S"]]:
        """Solve the terminal system from several starting guesses (Levenberg–Marquardt).

        Levenberg–Marquardt rather than Newton because where the conditions are
        dependent the Jacobian is singular on the whole solution set.

        **Arguments:**

        - `starts`: starting guesses z = (q̇(0), t_f), one per row.
        - `args`: the problem parameters.
        - `rtol`, `atol`, `max_steps`: the solver's options.

        **Returns:**

        `(z, residual_norm)`: the end point of each solve and ‖F(z)‖₂ there.
        """
        solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

        @jax.vmap
        def one(z0):
            sol = optx.least_squares(
                self.residual, solver, z0, args, max_steps=max_steps, throw=False
            )
            return sol.value, jnp.linalg.norm(self.residual(sol.value, args))

        return eqx.filter_jit(one)(jnp.asarray(starts))

    def trajectory(self, z: Float[Array, " n+1"], args: PyTree, ts=101) -> Trajectory:
        """The extremal z = (q̇(0), t_f) on a time grid (see `DockingProblem.trajectory`)."""
        if isinstance(ts, int):
            ts = jnp.linspace(0.0, 1.0, ts) * z[-1]
        return self.problem.extremal_trajectory(z[:-1], z[-1], args, ts)

    def final_time_curve(
        self,
        qdot0: Float[Array, " n"],
        t_f: float,
        args: PyTree,
        *,
        through: tuple[float, ...] = (),
        span: tuple[float, float] = (0.75, 3.0),
        step: float = 0.05,
        tol: float = 1e-10,
    ) -> tuple[TerminalRank, list[dict]]:
        """The curve of solutions of a rank-deficient square system, followed in t_f.

        Where the terminal conditions are dependent (the paper's Example 2), the square
        system has a curve of solutions, not isolated ones. At the solution `(qdot0, t_f)`
        this finds which conditions are dependent; then, for fixed t_f stepped away from
        `t_f` in both directions, it solves the independent ones for q̇(0) by
        Levenberg–Marquardt from the previous point (natural-parameter continuation in t_f)
        and keeps each point where all the conditions hold to `tol`. A branch ends where
        they stop holding (the curve turned back in t_f, or the solve lost it).

        **Arguments:**

        - `qdot0`, `t_f`: a solution of the square system.
        - `args`: the problem parameters.
        - `through`: more final times to visit on the way (e.g. one a paper prints).
        - `span`: the smallest and largest t_f to go to.
        - `step`: the step in t_f.
        - `tol`: the largest ‖F‖ of a point on the curve.

        **Returns:**

        `(rank, points)`: the [`dockhomotopy.TerminalRank`][] at the solution, and the
        points, dicts with `t_f`, `cost` and `residual` (of all the conditions), sorted by
        t_f.
        """
        rank = terminal_rank(self.problem, qdot0, t_f, args)
        names = self.problem.condition_names
        keep = jnp.array([i for i, name in enumerate(names) if name not in rank.dependent])
        solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)

        @jax.jit
        def solve_at(qdot0, t_f):
            fn = lambda q, t: self.residual(jnp.append(q, t), args)[keep]
            sol = optx.least_squares(fn, solver, qdot0, t_f, max_steps=100, throw=False)
            z = jnp.append(sol.value, t_f)
            return sol.value, jnp.linalg.norm(self.residual(z, args)), self.cost(z, args)

        t0 = float(t_f)
        points = []
        for stop, sign in ((span[0], -1.0), (span[1], 1.0)):
            grid = list(np.arange(t0, stop + sign * 1e-9, sign * step)[1:])
            extra = [t for t in through if (t - t0) * sign > 0]
            if extra:
                grid = sorted(grid + extra, reverse=sign < 0)
            q = jnp.asarray(qdot0)
            for t in [t0] + grid:
                q, norm, cost = solve_at(q, jnp.asarray(t))
                norm = float(norm)
                if not (math.isfinite(norm) and norm <= tol):
                    break
                points.append({"t_f": float(t), "cost": float(cost), "residual": norm})
        unique = {round(p["t_f"], 12): p for p in points}
        return rank, [unique[k] for k in sorted(unique)]
