"""The dense linear algebra of one normal-flow corrector iteration.

Given the n x (n+1) Jacobian A of the homotopy map and its value r, one factorisation
gives both the unit tangent t (A t = 0, oriented along a reference direction) and the
minimum-norm (Moore-Penrose) Newton step A^+ r.

Two factorisations are offered. "qr" is HOMPACK's: a QR of A^T. "lu" factors the square
augmented matrix [A; t_ref^T] with partial pivoting, about half the cost of the QR for the
small systems here (measured on CPU for n = 9 under vmap: 1.4 us against 2.5 us per lane;
written-out elimination in jax.numpy was slower than either). Both give the same exact
quantities: the tangent solves [A; t_ref^T] x = e_{n+1}, and the min-norm step is any
solution of A dz = r with its component along the null vector t removed.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float


class NewtonTangent(eqx.Module):
    step: Float[Array, " n1"]
    tangent: Float[Array, " n1"]
    rcond: Float[Array, ""]


def lu_solve(m: Float[Array, "N N"], b: Float[Array, "N k"]):
    """Solves m x = b by LU with partial pivoting (LAPACK's getrf/getrs on the CPU).

    **Returns:** `(x, rcond)` where `rcond` = min |pivot| / max |pivot| (0 when singular).
    """
    lu, piv = jsl.lu_factor(m)
    pivots = jnp.abs(jnp.diagonal(lu))
    x = jsl.lu_solve((lu, piv), b)
    return x, jnp.min(pivots) / jnp.maximum(jnp.max(pivots), jnp.finfo(m.dtype).tiny)


def _newton_tangent_lu(jac, r, t_ref):
    n = jac.shape[0]
    m = jnp.concatenate([jac, t_ref[None, :]], axis=0)
    rhs = jnp.zeros((n + 1, 2), jac.dtype)
    rhs = rhs.at[:n, 0].set(r).at[n, 1].set(1.0)
    x, rcond = lu_solve(m, rhs)
    t = x[:, 1]
    t = t / jnp.linalg.norm(t)  # t . t_ref = 1/||x|| > 0: orientation is kept by construction
    step = x[:, 0]
    step = step - jnp.dot(step, t) * t
    return NewtonTangent(step, t, rcond)


def _newton_tangent_qr(jac, r, t_ref):
    n = jac.shape[0]
    q, rr = jnp.linalg.qr(jac.T, mode="complete")
    r1 = rr[:n, :]
    t = q[:, n]
    t = jnp.where(jnp.dot(t, t_ref) < 0, -t, t)
    step = q[:, :n] @ jsl.solve_triangular(r1.T, r, lower=True)
    diag = jnp.abs(jnp.diagonal(r1))
    rcond = jnp.min(diag) / jnp.maximum(jnp.max(diag), jnp.finfo(jac.dtype).tiny)
    return NewtonTangent(step, t, rcond)


def newton_and_tangent(
    jac: Float[Array, "n n1"], r: Float[Array, " n"], t_ref: Float[Array, " n1"], method: str
) -> NewtonTangent:
    """Min-norm Newton step A^+ r and unit tangent of A, oriented so that t . t_ref > 0.

    **Arguments:**

    - `jac`: the n x (n+1) Jacobian A.
    - `r`: the residual at the point where A was evaluated.
    - `t_ref`: the reference direction (the previous unit tangent).
    - `method`: "lu" or "qr".

    **Returns:** a `NewtonTangent` with `step` (n+1), `tangent` (n+1) and `rcond`, a cheap
    estimate of how far the factorised matrix is from singular.
    """
    if method == "lu":
        return _newton_tangent_lu(jac, r, t_ref)
    return _newton_tangent_qr(jac, r, t_ref)


def square_solve(jac: Float[Array, "n n"], r: Float[Array, " n"], method: str):
    """Newton step of a square system. **Returns:** `(step, rcond)`."""
    if method == "lu":
        x, rcond = lu_solve(jac, r[:, None])
        return x[:, 0], rcond
    q, rr = jnp.linalg.qr(jac)
    step = jsl.solve_triangular(rr, q.T @ r, lower=False)
    diag = jnp.abs(jnp.diagonal(rr))
    return step, jnp.min(diag) / jnp.maximum(jnp.max(diag), jnp.finfo(jac.dtype).tiny)
