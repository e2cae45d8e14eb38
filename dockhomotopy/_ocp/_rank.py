"""Rank of the terminal conditions: which of them are independent at a solution."""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree, Scalar

from ._problem import DockingProblem


class TerminalRank(NamedTuple):
    """The rank report of the terminal conditions at one endpoint.

    **Fields:**

    - `rank`: the numerical rank of the stacked gradients [u₁ … u_m; v₁ … v_mv].
    - `num_conditions`: how many conditions there are.
    - `singular_values`: of the stacked gradients, each row scaled to unit length.
    - `independent`: names of a maximal independent subset, chosen in order (pose
        conditions first, then velocity conditions).
    - `dependent`: names of the conditions left out of it.
    - `match`, `match_velocity`: the indices of the independent subset, ready to build a
        [`dockhomotopy.DockingProblem`][] with.
    """

    rank: int
    num_conditions: int
    singular_values: np.ndarray
    independent: tuple[str, ...]
    dependent: tuple[str, ...]
    match: tuple[int, ...]
    match_velocity: tuple[int, ...]

    @property
    def full(self) -> bool:
        """Whether the conditions are independent."""
        return self.rank == self.num_conditions


def _numerical_rank(rows: np.ndarray, rtol: float) -> int:
    if rows.shape[0] == 0:
        return 0
    s = np.linalg.svd(rows, compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], 1e-300)))


def terminal_rank(
    problem: DockingProblem,
    qdot0: Float[Array, " n"],
    t_f: Scalar,
    args: PyTree,
    rtol: float = 1e-8,
) -> TerminalRank:
    """Check whether the terminal conditions are independent at an extremal's end.

    The conditions F_j = 0 (and, for Problem 2, H_j = 0) are hypersurfaces in
    (q_f, t_f); their gradients uⱼ, vⱼ (eqs. 11 and 19) must be linearly independent for
    the multipliers to be unique and for the square system to have isolated roots. In
    the paper's Example 2 they are not: with straight-line extremals
    H_ψ = θ₃/t_f − 1 and F_ψ = θ₃ − t_f vanish together, v_ψ = u_ψ / t_f, the rank is 5
    of 6 and the "trivial" system has a curve of solutions.

    Not for use under jit (the report holds Python values).

    **Arguments:**

    - `problem`: the docking problem whose conditions are checked.
    - `qdot0`, `t_f`: the extremal (q(0) = C₀, q̇(0) = `qdot0`) and its final time,
        e.g. a root of the terminal system or of the residual.
    - `args`: the problem parameters.
    - `rtol`: singular values below `rtol` times the largest count as zero.

    **Returns:**

    A [`dockhomotopy.TerminalRank`][].
    """
    u, v = problem.constraint_gradients(jnp.asarray(qdot0), jnp.asarray(t_f), args)
    rows = np.concatenate([np.asarray(u), np.asarray(v)])
    names = problem.condition_names
    indices = [("F", i) for i in problem.match] + [("G", i) for i in problem.match_velocity]
    norms = np.linalg.norm(rows, axis=1, keepdims=True)
    scaled = rows / np.where(norms > 0, norms, 1.0)
    singular_values = np.linalg.svd(scaled, compute_uv=False) if rows.size else np.zeros(0)
    rank = _numerical_rank(scaled, rtol)
    keep: list[int] = []
    for j in range(rows.shape[0]):
        if _numerical_rank(scaled[keep + [j]], rtol) > len(keep):
            keep.append(j)
    independent = tuple(names[j] for j in keep)
    dependent = tuple(names[j] for j in range(rows.shape[0]) if j not in keep)
    match = tuple(i for j, (kind, i) in enumerate(indices) if j in keep and kind == "F")
    match_velocity = tuple(i for j, (kind, i) in enumerate(indices) if j in keep and kind == "G")
    return TerminalRank(
        rank, rows.shape[0], singular_values, independent, dependent, match, match_velocity
    )


def independent_problem(problem: DockingProblem, report: TerminalRank) -> DockingProblem:
    """The same docking problem with only the independent conditions of `report`.

    **Arguments:**

    - `problem`: the original problem.
    - `report`: a [`dockhomotopy.TerminalRank`][] computed for it.

    **Returns:**

    A [`dockhomotopy.DockingProblem`][] with `match` and `match_velocity` reduced to the
    independent subset (and the same robot, target, φ and shooting options).
    """
    kind = 2 if report.match_velocity else problem.kind
    return DockingProblem(
        problem.robot,
        problem.target,
        problem.lagrangian,
        kind=kind,
        match=report.match,
        match_velocity=report.match_velocity if kind == 2 else None,
        shooting=problem.shooting,
        initial_key=problem.initial_key,
    )
