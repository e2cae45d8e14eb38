"""Second-order conditions at a root: is the extremal a minimum of the cost on the
terminal-constraint set, a maximum, or a saddle?"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

if TYPE_CHECKING:
    from ._problem import DockingProblem


def reduced_hessian(
    problem: DockingProblem, w: Float[Array, " N"], args: PyTree
) -> Float[Array, "k k"]:
    """The Hessian of the cost on the terminal-constraint set at a root w.

    Extremals from C₀ are parametrised by z = (q̇(0), t_f). At a root, with the
    multipliers d, e of w, this is Zᵀ ∇²ℒ Z where ℒ(z) = L(z) − d·F(z) − e·G(z) and the
    columns of Z span the null space of the constraint Jacobian ∂(F, G)/∂z. Second-order
    conditions are invariant under the change of coordinates (q̇(0), t_f) ↦ (q_f, t_f), so
    this classifies the root on the constraint set in (q_f, t_f) as well.

    **Arguments:**

    - `problem`: the docking problem.
    - `w`: a root of its residual, shape `(num_unknowns,)`.
    - `args`: the problem parameters.

    **Returns:**

    The reduced Hessian, `(k, k)` with k = n + 1 − (number of conditions) (assuming
    independent conditions).
    """
    qdot0, d, e, t_f = problem.split(w)
    n = problem.num_coordinates
    z = jnp.concatenate([qdot0, jnp.reshape(t_f, (1,))])

    def constraints(z_):
        end = problem.flow(z_[:n], z_[n], args)
        return jnp.concatenate(
            [
                problem.pose_conditions(end.q_f, end.t_f, args),
                problem.velocity_conditions(end.q_f, end.qdot_f, end.t_f, args),
            ]
        )

    cost = lambda z_: problem.flow(z_[:n], z_[n], args).cost
    return constrained_hessian(cost, constraints, z, jnp.concatenate([d, e]))


def constrained_hessian(cost, constraints, z, multipliers) -> Float[Array, "k k"]:
    """Zᵀ ∇²(cost − multipliers · constraints) Z at z, the columns of Z an orthonormal basis
    of the null space of ∂constraints/∂z: the reduced Hessian of any finite-dimensional
    parametrisation z of the extremals (functions `cost(z)`, `constraints(z)`)."""
    lagrangian = lambda z_: cost(z_) - multipliers @ constraints(z_)
    hessian = jax.jacfwd(jax.jacfwd(lagrangian))(z)
    jac = jax.jacfwd(constraints)(z)
    _, _, vt = jnp.linalg.svd(jac, full_matrices=True)
    basis = vt[multipliers.shape[0] :].T
    hessian = 0.5 * (hessian + hessian.T)
    return basis.T @ hessian @ basis


def second_order_kind(hessian: Float[np.ndarray, "k k"], rtol: float = 1e-7) -> str:
    """What the eigenvalues of a reduced Hessian say about a stationary point.

    **Arguments:**

    - `hessian`: a `(k, k)` matrix (symmetrised here); k = 0 is a minimum (an isolated
        point of the constraint set).
    - `rtol`: eigenvalues below `rtol` times the largest in magnitude count as zero.

    **Returns:**

    `"minimum"`, `"maximum"`, `"saddle"` or `"degenerate"` (a zero eigenvalue and no sign
    change).
    """
    hessian = np.asarray(hessian)
    eig = np.linalg.eigvalsh(0.5 * (hessian + hessian.T))
    if eig.size == 0:
        return "minimum"
    scale = max(float(np.max(np.abs(eig))), 1e-300)
    positive, negative = eig > rtol * scale, eig < -rtol * scale
    if positive.any() and negative.any():
        return "saddle"
    if positive.all():
        return "minimum"
    if negative.all():
        return "maximum"
    return "degenerate"
