"""The paper's three examples (Section 4), plus a weighted variant, as (problem, args)."""

import jax.numpy as jnp
from jaxtyping import PyTree

from ._ocp import DockingProblem, WeightedSpeed
from ._robots import PlanarManipulator
from ._targets import LinearTarget


def _args(r0, v) -> PyTree:
    return {
        "r0": jnp.asarray(r0, dtype=jnp.float64),
        "v": jnp.asarray(v, dtype=jnp.float64),
        "link_lengths": jnp.array([10.0, 10.0, 2.0]),
        "C0": jnp.zeros(5),
    }


def example1_args(beta_deg=45.0) -> PyTree:
    """The parameters of Example 1: target (10t, 10 + 10t, β) (eq. 31), L = (10, 10, 2), C₀ = 0."""
    beta = jnp.deg2rad(jnp.asarray(beta_deg, dtype=jnp.float64))
    return _args(jnp.stack([0.0, 10.0, beta]), [10.0, 10.0, 0.0])


def example1(beta_deg: float = 45.0, lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 1: Problem 1, pose match with the target of eq. 31 (n = 5, m = 3, 9 unknowns).

    **Arguments:**

    - `beta_deg`: the target orientation β in degrees (an array gives a batch of `args`).
    - `lagrangian`: the running cost; default φ = q̇ᵀq̇ (eq. 30).

    **Returns:**

    `(problem, args)`. β enters only `args["r0"][2]`, so one compiled residual serves a
    whole β sweep. (The paper counts 2n + m + 1 = 14 unknowns: C₀ is known here.)
    """
    problem = DockingProblem(PlanarManipulator(3), LinearTarget(), lagrangian, kind=1)
    return problem, example1_args(beta_deg)


def example2_args() -> PyTree:
    """The parameters of Examples 2 and 3: target (10t, 10 + 10t, t) (eq. 32)."""
    return _args([0.0, 10.0, 0.0], [10.0, 10.0, 1.0])


def example2(independent: bool = True, lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 2: Problem 2, pose and velocity match with the target of eq. 32.

    The paper counts n = 5, m = 3, n + 1 = 2m and calls the case trivial. But with
    straight-line extremals q̇_f = (q_f − C₀)/t_f, and H_ψ = θ₃/t_f − 1 = 0 is the same
    condition as F_ψ = θ₃ − t_f = 0: the six conditions have rank 5 and the "square"
    system has a curve of solutions (see [`dockhomotopy.terminal_rank`][]). With
    `independent=True` (the default) the dependent ψ-velocity condition is dropped,
    leaving a nontrivial Problem 2 with 5 conditions and 11 unknowns in which the
    transversality condition picks the optimum.

    **Arguments:**

    - `independent`: drop the dependent condition (default), or keep all six.
    - `lagrangian`: the running cost; default φ = q̇ᵀq̇.

    **Returns:**

    `(problem, args)`.
    """
    match_velocity = (0, 1) if independent else (0, 1, 2)
    problem = DockingProblem(
        PlanarManipulator(3),
        LinearTarget(),
        lagrangian,
        kind=2,
        match=(0, 1, 2),
        match_velocity=match_velocity,
    )
    return problem, example2_args()


def example3(lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 3: Problem 2, position and velocity match only (m = 2), 10 unknowns.

    **Arguments:**

    - `lagrangian`: the running cost; default φ = q̇ᵀq̇.

    **Returns:**

    `(problem, args)` for the target of eq. 32.
    """
    problem = DockingProblem(PlanarManipulator(3), LinearTarget(), lagrangian, kind=2, match=(0, 1))
    return problem, example2_args()


def weighted_example(kind: int = 2) -> tuple[DockingProblem, PyTree]:
    """Example 3's docking (position and velocity, m = 2) with φ = q̇ᵀM(q)q̇.

    M(q) = I + diag(0, 0, cos²θ₁, cos²θ₂, cos²θ₃) ([`dockhomotopy.link_cosine_mass`][]):
    the extremals curve, the flow map and its sensitivities are computed numerically.

    **Arguments:**

    - `kind`: 2 (default, soft docking with position and velocity) or 1 (position only).

    **Returns:**

    `(problem, args)` for the target of eq. 32.
    """
    problem = DockingProblem(
        PlanarManipulator(3), LinearTarget(), WeightedSpeed(), kind=kind, match=(0, 1)
    )
    return problem, example2_args()
