"""The dense linear algebra of one normal-flow corrector iteration.

Given the n x (n+1) Jacobian A of the homotopy map and its value r, one factorisation
gives both the unit tangent t (A t = 0, oriented along a reference direction) and the
minimum-norm (Moore-Penrose) Newton step A^+ r.

Three methods. "gauss" and "lu" both eliminate the square augmented matrix [A; t_ref^T]
with partial pivoting: "gauss" by Gauss-Jordan elimination written out in jax.numpy
(unrolled, so for small systems), "lu" with LAPACK's getrf/getrs. "qr" is HOMPACK's: a QR
of A^T. All give the same exact quantities: the tangent solves [A; t_ref^T] x = e_{n+1},
and the min-norm step is any solution of A dz = r with its component along the null vector
t removed. "auto" (the default) takes "gauss" up to `GAUSS_MAX_SIZE` unknowns and "lu"
above.

Measured on this project's 2-core CPU for Example 1 (n = 9) under vmap (64 lanes): "gauss"
about 0.42 us per lane (its earlier form, elimination below the pivots plus LAPACK's
triangular solve, 1.0 us), "lu" about 1.2 us, "qr" about 2.5 us. "gauss" makes no LAPACK
call, which matters with several host devices: there, jaxlib's batched LAPACK kernels wait
on the thread pool that runs the devices' programs, and two devices on two cores deadlock.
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
    # sign(det [A; tangent^T]): constant along a regular zero curve, so a change of sign
    # between accepted points means the tangent was oriented backwards (0: singular).
    orientation: Float[Array, ""]


def _parity(order) -> Float[Array, ""]:
    # The sign (+1 or -1) of the permutation listing the rows `order` (a list of integer
    # scalars of static length), by counting inversions.
    inversions = jnp.zeros((), jnp.int32)
    for i in range(len(order)):
        for j in range(i + 1, len(order)):
            inversions = inversions + (order[i] > order[j]).astype(jnp.int32)
    return 1.0 - 2.0 * (inversions % 2).astype(jnp.float64)


def _pivot_ratio(diagonal: Float[Array, " N"]) -> Float[Array, ""]:
    # min |pivot| / max |pivot| of a triangular factor: 0 when singular.
    pivots = jnp.abs(diagonal)
    return jnp.min(pivots) / jnp.maximum(jnp.max(pivots), jnp.finfo(diagonal.dtype).tiny)


def _lu(m, b):
    lu, piv = jsl.lu_factor(m)
    swaps = jnp.sum(piv != jnp.arange(piv.shape[0]))
    parity = 1.0 - 2.0 * (swaps % 2).astype(m.dtype)
    return jsl.lu_solve((lu, piv), b), jnp.diagonal(lu), parity


def lu_solve(m: Float[Array, "N N"], b: Float[Array, "N k"]):
    """Solves m x = b by LU with partial pivoting (LAPACK's getrf/getrs on the CPU).

    **Returns:** `(x, rcond)` where `rcond` = min |pivot| / max |pivot| (0 when singular).
    """
    x, pivots, _ = _lu(m, b)
    return x, _pivot_ratio(pivots)


def gauss_solve(m: Float[Array, "N N"], b: Float[Array, "N k"]):
    """Solves m x = b by Gauss-Jordan elimination with partial pivoting, written out in
    jax.numpy (no LAPACK call). Rows are never swapped: step k takes the largest unused
    pivot in column k (the first, on ties) and eliminates column k from every other row,
    used or not, so that no triangular solve is left at the end; the columns already
    eliminated are dropped as it goes. Its forward error is that of LU with partial
    pivoting (what a Newton step needs); its residual ||m x - b|| can be larger by up to
    the condition number (Peters & Wilkinson, 1975).

    **Returns:** `(x, rcond)` as for `lu_solve`.
    """
    x, pivots, _ = _gauss_jordan(m, b)
    return x, _pivot_ratio(pivots)


def _gauss_jordan(m, b):
    # `gauss_solve`, returning the pivots (column by column) instead of their ratio, and the
    # parity of the pivot rows' order (det m = parity * prod(pivots)).
    size = m.shape[0]
    rest = jnp.concatenate([m, b], axis=1)  # columns k.. of the augmented matrix
    rows = jnp.arange(size)
    free = jnp.ones((size,), jnp.bool_)  # rows not yet used as a pivot
    chosen, pivots = [], []
    for _ in range(size):
        col = rest[:, 0]
        first = jnp.argmax(jnp.where(free, jnp.abs(col), -1.0))
        prow = rest[first]
        pivot = prow[0]
        others = rows != first
        free = free & others
        factor = jnp.where(others, col / jnp.where(pivot == 0, 1.0, pivot), 0.0)
        rest = rest[:, 1:] - factor[:, None] * prow[None, 1:]
        chosen.append(first)
        pivots.append(pivot)
    pivots = jnp.stack(pivots)
    x = rest[jnp.stack(chosen)] / pivots[:, None]
    return x, pivots, _parity(chosen)


# Largest system "auto" eliminates with `gauss_solve` (unrolled: compile time grows with it).
GAUSS_MAX_SIZE = 24

METHODS = ("auto", "gauss", "lu", "qr")

# The methods that eliminate a square system: `(x, pivots, parity)`, pivots column by column.
_ELIMINATION = {"gauss": _gauss_jordan, "lu": _lu}


def resolve(method: str, size: int) -> str:
    """The concrete method for a square system of `size` unknowns."""
    if method == "auto":
        return "gauss" if size <= GAUSS_MAX_SIZE else "lu"
    return method


def _newton_tangent_elimination(jac, r, t_ref, solve):
    n = jac.shape[0]
    m = jnp.concatenate([jac, t_ref[None, :]], axis=0)
    rhs = jnp.zeros((n + 1, 2), jac.dtype)
    rhs = rhs.at[:n, 0].set(r).at[n, 1].set(1.0)
    x, pivots, parity = solve(m, rhs)
    # Partial pivoting eliminates the alpha column first, from every row. Its pivot is as
    # large as the point's scale (the column is F(w) - (w - a)) and says nothing of rank
    # unless it is 0; the pivots after it are those of the rest of the matrix with alpha
    # eliminated, and their ratio does not change with the units of alpha or the anchor.
    rcond = jnp.where(pivots[0] != 0, _pivot_ratio(pivots[1:]), 0.0)
    t = x[:, 1]
    t = t / jnp.linalg.norm(t)  # t . t_ref = 1/||x|| > 0: orientation is kept by construction
    step = x[:, 0]
    step = step - jnp.dot(step, t) * t
    # det [A; t^T] has the sign of det [A; t_ref^T] = parity * prod(pivots): t is the null
    # vector c of A (its cofactor vector) divided by t_ref . c.
    orientation = parity * jnp.prod(jnp.sign(pivots))
    return NewtonTangent(step, t, rcond, orientation)


def _power_of_two_reciprocal(x):
    # 2^-e with 2^(e-1) <= x < 2^e (1 where x is 0 or not finite): exact to scale by.
    ok = (x > 0) & jnp.isfinite(x)
    _, e = jnp.frexp(jnp.where(ok, x, 1.0))
    return jnp.where(ok, jnp.ldexp(jnp.ones_like(x), jnp.clip(-e, -1000, 1000)), 1.0)


def _newton_tangent_qr(jac, r, t_ref):
    # diag(R) of jac^T changes with the units of the unknowns and of alpha, as elimination
    # pivots after the first do not: so the QR is of jac with its columns scaled to a
    # largest entry in [0.5, 1), and its null vector and solution are scaled back.
    n = jac.shape[0]
    col = _power_of_two_reciprocal(jnp.max(jnp.abs(jac), axis=0))
    q, rr = jnp.linalg.qr((jac * col[None, :]).T, mode="complete")
    r1 = rr[:n, :]
    t = col * q[:, n]
    t = t / jnp.linalg.norm(t)
    t = jnp.where(jnp.dot(t, t_ref) < 0, -t, t)
    particular = col * (q[:, :n] @ jsl.solve_triangular(r1.T, r, lower=True))
    step = particular - jnp.dot(particular, t) * t  # the minimum-norm solution
    rcond = _pivot_ratio(jnp.diagonal(r1))
    orientation = jnp.sign(jnp.linalg.det(jnp.concatenate([jac, t[None, :]], axis=0)))
    return NewtonTangent(step, t, rcond, orientation)


def newton_and_tangent(
    jac: Float[Array, "n n1"], r: Float[Array, " n"], t_ref: Float[Array, " n1"], method: str
) -> NewtonTangent:
    """Min-norm Newton step A^+ r and unit tangent of A, oriented so that t . t_ref > 0.

    **Arguments:**

    - `jac`: the n x (n+1) Jacobian A.
    - `r`: the residual at the point where A was evaluated.
    - `t_ref`: the reference direction (the previous unit tangent).
    - `method`: one of `METHODS`.

    **Returns:** a `NewtonTangent` with `step` (n+1), `tangent` (n+1) and `rcond`, a cheap
    estimate of how far the factorised matrix is from singular, which does not change with
    the units of alpha (so with the size of the anchor: `w - 1` from 1e10 (1, 1) had a
    ratio of 1e-20 when the alpha pivot counted). It does change with the relative size of
    the equations and of the unknowns: scale them (with "qr", only of the equations).
    """
    method = resolve(method, jac.shape[1])
    if method in _ELIMINATION:
        return _newton_tangent_elimination(jac, r, t_ref, _ELIMINATION[method])
    return _newton_tangent_qr(jac, r, t_ref)


def square_solve(jac: Float[Array, "n n"], r: Float[Array, " n"], method: str):
    """Newton step of a square system. **Returns:** `(step, rcond)`."""
    method = resolve(method, jac.shape[0])
    if method in _ELIMINATION:
        x, pivots, _ = _ELIMINATION[method](jac, r[:, None])
        return x[:, 0], _pivot_ratio(pivots)
    q, rr = jnp.linalg.qr(jac)
    step = jsl.solve_triangular(rr, q.T @ r, lower=False)
    return step, _pivot_ratio(jnp.diagonal(rr))
