"""The dense linear algebra of one normal-flow corrector iteration, as solver objects.

Given the n x (n+1) Jacobian A of the homotopy map and its value r, one factorisation
gives both the unit tangent t (A t = 0, oriented along a reference direction) and the
minimum-norm (Moore-Penrose) Newton step A^+ r; the end game also needs the Newton step of
a square system.

Three solvers. `GaussJordan` and `LU` both eliminate the square augmented matrix
[A; t_ref^T] with partial pivoting: `GaussJordan` by Gauss-Jordan elimination written out in
jax.numpy (for small systems, without any LAPACK call), `LU` with LAPACK's getrf/getrs.
`QR` is HOMPACK's: a QR of A^T. All give the same exact quantities: the tangent solves
[A; t_ref^T] x = e_{n+1}, and the min-norm step is any solution of A dz = r with its
component along the null vector t removed. `AutoLinearSolver` (the default) takes
`GaussJordan` up to `GAUSS_MAX_SIZE` unknowns and `LU` above. The square Newton steps of
`LU` and `QR` are lineax's `LU` and `QR` solves; the augmented systems need the pivots and
the sign of the determinant, which lineax's solvers do not return.

`compact()` gives the variant a tracker uses where it calls a solver only a few times per
path (the start and the end game): there `GaussJordan` is one loop over the columns, which
compiles small, instead of written out column by column, which runs fast.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx
from jaxtyping import Array, Float

from ._deprecated import warn_once


class NewtonTangent(eqx.Module):
    step: Float[Array, " n1"]
    tangent: Float[Array, " n1"]
    rcond: Float[Array, ""]
    # sign(det [A; tangent^T]): constant along a regular zero curve, so a change of sign
    # between accepted points means the tangent was oriented backwards (0: singular).
    orientation: Float[Array, ""]


def _parity(order: Array) -> Float[Array, ""]:
    # The sign (+1 or -1) of the permutation listing the rows `order`, by counting
    # inversions (pairs i < j with order[i] > order[j]).
    index = jnp.arange(order.shape[0])
    pairs = (index[:, None] < index[None, :]) & (order[:, None] > order[None, :])
    inversions = jnp.sum(pairs.astype(jnp.int32))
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


def _pivot_step(aug, k, free, rows):
    # One column of both eliminations: the largest pivot in column k among the free rows
    # (the first, on ties), its row, the rows that are not it, and each row's factor.
    col = aug[:, k]
    first = jnp.argmax(jnp.where(free, jnp.abs(col), -1.0))
    prow = aug[first]
    pivot = prow[k]
    others = rows != first
    factor = jnp.where(others, col / jnp.where(pivot == 0, 1.0, pivot), 0.0)
    return first, prow, pivot, others, factor


def _gauss_jordan(m, b):
    # `gauss_solve`, returning the pivots (column by column) instead of their ratio, and the
    # parity of the pivot rows' order (det m = parity * prod(pivots)). Written out column by
    # column: fast to run, and compiled to a program that grows with the size.
    size = m.shape[0]
    rest = jnp.concatenate([m, b], axis=1)  # columns k.. of the augmented matrix
    rows = jnp.arange(size)
    free = jnp.ones((size,), jnp.bool_)  # rows not yet used as a pivot
    chosen, pivots = [], []
    for _ in range(size):
        first, prow, pivot, others, factor = _pivot_step(rest, 0, free, rows)
        free = free & others
        rest = rest[:, 1:] - factor[:, None] * prow[None, 1:]
        chosen.append(first)
        pivots.append(pivot)
    pivots = jnp.stack(pivots)
    x = rest[jnp.stack(chosen)] / pivots[:, None]
    return x, pivots, _parity(jnp.stack(chosen))


def _gauss_jordan_loop(m, b):
    # `_gauss_jordan` as one `fori_loop` over the columns: each call site compiles to one
    # loop body whatever the size, and runs slower (a loop trip per column). Step k updates
    # every column of the augmented matrix; the columns before k are never read again, so
    # the columns that are read get the arithmetic of `_gauss_jordan` (the same values, bit
    # for bit, in a test).
    size = m.shape[0]
    rows = jnp.arange(size)

    def eliminate(k, carry):
        aug, free, chosen, pivots = carry
        first, prow, pivot, others, factor = _pivot_step(aug, k, free, rows)
        aug = aug - factor[:, None] * prow[None, :]
        first = first.astype(chosen.dtype)
        return aug, free & others, chosen.at[k].set(first), pivots.at[k].set(pivot)

    start = (
        jnp.concatenate([m, b], axis=1),
        jnp.ones((size,), jnp.bool_),  # rows not yet used as a pivot
        jnp.zeros((size,), rows.dtype),
        jnp.zeros((size,), m.dtype),
    )
    aug, _, chosen, pivots = jax.lax.fori_loop(0, size, eliminate, start)
    x = aug[chosen, size:] / pivots[:, None]
    return x, pivots, _parity(chosen)


# Largest system `AutoLinearSolver` eliminates with `GaussJordan` by default (the step's
# written-out elimination compiles to a program that grows with the size).
GAUSS_MAX_SIZE = 24


def _newton_tangent_elimination(jac, r, t_ref, eliminate):
    n = jac.shape[0]
    m = jnp.concatenate([jac, t_ref[None, :]], axis=0)
    rhs = jnp.zeros((n + 1, 2), jac.dtype)
    rhs = rhs.at[:n, 0].set(r).at[n, 1].set(1.0)
    x, pivots, parity = eliminate(m, rhs)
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


def _square_lineax(jac, r, solver):
    # A square Newton step by a lineax solve; non-finite where jac is singular, as before.
    operator = lx.MatrixLinearOperator(jac)
    return lx.linear_solve(operator, r, solver, throw=False).value


class AbstractLinearSolver(eqx.Module):
    """How a corrector iteration solves its linear systems.

    A subclass gives `newton_and_tangent` (the n x (n+1) system of the normal flow) and
    `newton_step` (the square system of the end game at alpha = 1), and says whether it
    calls LAPACK (`uses_lapack`): `track_batch` over several CPU devices allows only
    solvers that do not (jaxlib's batched LAPACK kernels wait on the thread pool that runs
    the devices' programs, and two devices on two cores deadlock).
    """

    @abc.abstractmethod
    def newton_and_tangent(
        self, jac: Float[Array, "n n1"], r: Float[Array, " n"], t_ref: Float[Array, " n1"]
    ) -> NewtonTangent:
        """Min-norm Newton step A^+ r and unit tangent of A = `jac`, oriented so that
        t . t_ref > 0.

        **Arguments:**

        - `jac`: the n x (n+1) Jacobian A.
        - `r`: the residual where A was evaluated.
        - `t_ref`: the reference direction (the previous unit tangent).

        **Returns:** a `NewtonTangent` with `step` (n+1), `tangent` (n+1), `rcond`, and
        `orientation`, the sign of det [A; tangent^T].
        """

    @abc.abstractmethod
    def newton_step(
        self, jac: Float[Array, "n n"], r: Float[Array, " n"]
    ) -> tuple[Float[Array, " n"], Float[Array, ""]]:
        """The Newton step `jac^-1 r` of a square system. **Returns:** `(step, rcond)`;
        `rcond` may be NaN where the solver does not estimate it."""

    @abc.abstractmethod
    def uses_lapack(self, size: int) -> bool:
        """Whether a system with `size` columns is solved by LAPACK calls."""

    def resolve(self, size: int) -> AbstractLinearSolver:
        """The concrete solver for systems with `size` columns (itself, unless automatic)."""
        del size
        return self

    def compact(self) -> AbstractLinearSolver:
        """The same solver (the same values, bit for bit) compiled to a smaller program that
        may run slower: for the call sites that run a few times per path. Itself unless a
        subclass has such a variant."""
        return self


class GaussJordan(AbstractLinearSolver):
    """Gauss-Jordan elimination with partial pivoting in jax.numpy (see `gauss_solve`): for
    small systems, and the only solver without a LAPACK call.

    **Arguments:**

    - `loop`: False (the default) writes the elimination out column by column, which runs
        fastest and compiles to a program that grows with the size; True runs it as one
        `fori_loop` over the columns, with the same values bit for bit, a program of one
        column's size, and a loop trip per column. `compact()` is the loop.
    """

    loop: bool = eqx.field(static=True, default=False)

    def _eliminate(self, m, b):
        return (_gauss_jordan_loop if self.loop else _gauss_jordan)(m, b)

    def newton_and_tangent(self, jac, r, t_ref):
        return _newton_tangent_elimination(jac, r, t_ref, self._eliminate)

    def newton_step(self, jac, r):
        x, pivots, _ = self._eliminate(jac, r[:, None])
        return x[:, 0], _pivot_ratio(pivots)

    def compact(self):
        return GaussJordan(loop=True)

    def uses_lapack(self, size):
        return False


class LU(AbstractLinearSolver):
    """LU with partial pivoting by LAPACK (getrf/getrs): the augmented system by
    `jax.scipy.linalg`, the end game's square system by `lineax.LU`."""

    def newton_and_tangent(self, jac, r, t_ref):
        return _newton_tangent_elimination(jac, r, t_ref, _lu)

    def newton_step(self, jac, r):
        return _square_lineax(jac, r, lx.LU()), jnp.asarray(jnp.nan, jac.dtype)

    def uses_lapack(self, size):
        return True


class QR(AbstractLinearSolver):
    """HOMPACK's method: a QR of the transposed Jacobian, its columns scaled by powers of
    two; the end game's square system by `lineax.QR`."""

    def newton_and_tangent(self, jac, r, t_ref):
        return _newton_tangent_qr(jac, r, t_ref)

    def newton_step(self, jac, r):
        return _square_lineax(jac, r, lx.QR()), jnp.asarray(jnp.nan, jac.dtype)

    def uses_lapack(self, size):
        return True


class AutoLinearSolver(AbstractLinearSolver):
    """`GaussJordan` for systems of up to `gauss_max_size` columns, `LU` above.

    **Arguments:**

    - `gauss_max_size`: the largest system eliminated by `GaussJordan` (default
        `GAUSS_MAX_SIZE`).
    - `loop`: that `GaussJordan`'s `loop` (see there); `compact()` sets it.
    """

    gauss_max_size: int = eqx.field(static=True, default=GAUSS_MAX_SIZE)
    loop: bool = eqx.field(static=True, default=False)

    def resolve(self, size):
        return GaussJordan(loop=self.loop) if size <= self.gauss_max_size else LU()

    def compact(self):
        return AutoLinearSolver(self.gauss_max_size, loop=True)

    def newton_and_tangent(self, jac, r, t_ref):
        return self.resolve(jac.shape[1]).newton_and_tangent(jac, r, t_ref)

    def newton_step(self, jac, r):
        return self.resolve(jac.shape[0]).newton_step(jac, r)

    def uses_lapack(self, size):
        return self.resolve(size).uses_lapack(size)


# The strings `NormalFlow(linear_solver=...)` took before the solvers were objects.
METHODS = {"auto": AutoLinearSolver, "gauss": GaussJordan, "lu": LU, "qr": QR}


def as_linear_solver(solver) -> AbstractLinearSolver:
    """`solver` as an `AbstractLinearSolver`; the old strings of `METHODS` still work, with
    a deprecation warning. Anything else is a one-line `ValueError`."""
    if isinstance(solver, AbstractLinearSolver):
        return solver
    if isinstance(solver, str) and solver in METHODS:
        new = METHODS[solver]
        warn_once(
            "linear_solver=str",
            f"NormalFlow(linear_solver={solver!r}) is deprecated: pass "
            f"linear_solver=dh.{new.__name__}() (strings map to AutoLinearSolver, GaussJordan, "
            "LU and QR).",
            stacklevel=4,
        )
        return new()
    raise ValueError(
        "NormalFlow: `linear_solver` must be an AbstractLinearSolver (AutoLinearSolver(), "
        f"GaussJordan(), LU() or QR()), got {solver!r}"
    )


def newton_and_tangent(
    jac: Float[Array, "n n1"], r: Float[Array, " n"], t_ref: Float[Array, " n1"], solver
) -> NewtonTangent:
    """`solver.newton_and_tangent(jac, r, t_ref)` (see `AbstractLinearSolver`); `solver` may
    also be one of the strings of `METHODS`."""
    return _quiet(solver).newton_and_tangent(jac, r, t_ref)


def square_solve(jac: Float[Array, "n n"], r: Float[Array, " n"], solver):
    """`solver.newton_step(jac, r)`: the Newton step of a square system. **Returns:**
    `(step, rcond)`."""
    return _quiet(solver).newton_step(jac, r)


def _quiet(solver) -> AbstractLinearSolver:
    # The module functions take the strings without a warning: they are internal.
    return METHODS[solver]() if isinstance(solver, str) else solver


def resolve(solver, size: int) -> AbstractLinearSolver:
    """The concrete solver for a system of `size` columns."""
    return _quiet(solver).resolve(size)
