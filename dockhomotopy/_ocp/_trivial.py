"""The trivial cases m = n + 1 and 2m = n + 1: the terminal conditions alone fix (q_f, t_f)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, PyTree

from ._problem import DockingProblem, Endpoint, Trajectory


class TrivialDockingProblem(eqx.Module):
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

    def cost(self, z: Float[Array, " n+1"], args: PyTree):
        """The cost ∫φ dt of the extremal z."""
        return self.endpoint(z, args).cost
