"""The corrector's linear algebra: the written-out elimination against LAPACK and QR."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dockhomotopy._homotopy._linalg import (
    GAUSS_MAX_SIZE,
    LU,
    QR,
    AutoLinearSolver,
    GaussJordan,
    gauss_solve,
    lu_solve,
)

SOLVERS = [GaussJordan(), LU(), QR()]

jax.config.update("jax_enable_x64", True)


def _matrices():
    key = jax.random.PRNGKey(11)
    out = [jax.random.normal(k, (10, 10)) for k in jax.random.split(key, 4)]
    # A zero leading diagonal and a block of zeros: no elimination without pivoting works.
    m = np.asarray(out[0]).copy()
    m[:4, :4] = 0.0
    out.append(jnp.asarray(m))
    # Equal magnitudes in a column (ties between candidate pivots).
    out.append(jnp.asarray(np.kron(np.eye(5), [[1.0, 2.0], [-1.0, 3.0]])))
    return out


@pytest.mark.parametrize("index", range(6))
def test_gauss_solve_matches_lapack(index):
    m = _matrices()[index]
    b = jax.random.normal(jax.random.PRNGKey(index), (10, 2))
    x, rcond = jax.jit(gauss_solve)(m, b)
    x_lu, rcond_lu = lu_solve(m, b)
    np.testing.assert_allclose(m @ x, b, atol=1e-11)
    np.testing.assert_allclose(x, x_lu, rtol=1e-9, atol=1e-9)
    assert 0 < float(rcond) <= 1 and 0 < float(rcond_lu) <= 1


def _exact_solve(m, b):
    # Gaussian elimination in exact rationals on the float64 entries, rounded once at the end.
    n = len(m)
    rows = [[Fraction(v) for v in m[i]] + [Fraction(v) for v in b[i]] for i in range(n)]
    for k in range(n):
        p = next(i for i in range(k, n) if rows[i][k] != 0)
        rows[k], rows[p] = rows[p], rows[k]
        for i in range(n):
            if i != k and rows[i][k] != 0:
                f = rows[i][k] / rows[k][k]
                rows[i] = [a - f * c for a, c in zip(rows[i], rows[k])]
    return np.array([[float(v / rows[i][i]) for v in rows[i][n:]] for i in range(n)])


def test_gauss_solve_forward_error_on_an_ill_conditioned_matrix():
    # Gauss-Jordan's forward error is LU's (its residual may be larger): cond = 1e10.
    rng = np.random.default_rng(0)
    u, _ = np.linalg.qr(rng.normal(size=(10, 10)))
    v, _ = np.linalg.qr(rng.normal(size=(10, 10)))
    m = u @ np.diag(np.logspace(0, -10, 10)) @ v.T
    b = rng.normal(size=(10, 2))
    x, rcond = gauss_solve(jnp.asarray(m), jnp.asarray(b))
    x_lu, _ = lu_solve(jnp.asarray(m), jnp.asarray(b))
    # The reference is the exact solution of the rounded system, by rational arithmetic:
    # against a LAPACK solve, LU's error can read 0 (the same kernel, the same rounding).
    x_ref = _exact_solve(m, b)
    scale = np.abs(x_ref).max()
    err, err_lu = np.abs(x - x_ref).max() / scale, np.abs(x_lu - x_ref).max() / scale
    assert err_lu > 0  # the reference is not one of the two solvers
    assert err < 1e-5 and err < 100 * err_lu
    assert float(rcond) < 1e-6


def test_gauss_solve_flags_a_singular_matrix():
    m = np.asarray(_matrices()[0]).copy()
    m[3] = 2 * m[5]
    _, rcond = gauss_solve(jnp.asarray(m), jnp.ones((10, 1)))
    assert float(rcond) < 1e-13


@pytest.mark.parametrize("method", SOLVERS, ids=repr)
def test_newton_and_tangent_methods_agree(method):
    jac = jax.random.normal(jax.random.PRNGKey(2), (9, 10))
    r = jax.random.normal(jax.random.PRNGKey(3), (9,))
    t_ref = jnp.ones(10) / jnp.sqrt(10.0)
    nt = jax.vmap(lambda j, r: method.newton_and_tangent(j, r, t_ref))(jac[None], r[None])
    step, t = nt.step[0], nt.tangent[0]
    np.testing.assert_allclose(jac @ t, 0, atol=1e-12)
    assert abs(float(jnp.linalg.norm(t)) - 1) < 1e-13 and float(t @ t_ref) > 0
    np.testing.assert_allclose(step, jnp.linalg.pinv(jac) @ r, atol=1e-11)
    dw, _ = method.newton_step(jac[:, :9], r)
    np.testing.assert_allclose(jac[:, :9] @ dw, r, atol=1e-11)


def test_auto_picks_elimination_for_small_systems():
    assert AutoLinearSolver().resolve(GAUSS_MAX_SIZE) == GaussJordan()
    assert AutoLinearSolver().resolve(GAUSS_MAX_SIZE + 1) == LU()
    assert QR().resolve(5) == QR()


@pytest.mark.parametrize("method", SOLVERS, ids=repr)
def test_orientation_is_the_sign_of_the_augmented_determinant(method):
    # sign(det [A; t^T]) for the tangent t returned: flipping the reference flips t and so
    # the sign, which is how the tracker tells a tangent oriented backwards.
    rng = np.random.default_rng(7)
    for _ in range(5):
        jac = jnp.asarray(rng.normal(size=(6, 7)))
        r = jnp.asarray(rng.normal(size=6))
        t_ref = jnp.asarray(rng.normal(size=7))
        for ref in (t_ref, -t_ref):
            nt = method.newton_and_tangent(jac, r, ref)
            expected = np.sign(np.linalg.det(np.vstack([np.asarray(jac), np.asarray(nt.tangent)])))
            assert float(nt.orientation) == expected
        flipped = method.newton_and_tangent(jac, r, -t_ref)
        assert float(flipped.orientation) == -float(
            method.newton_and_tangent(jac, r, t_ref).orientation
        )


def _both_systems(solver, jacs, rs):
    # The square Newton step and the augmented (Newton and tangent) system, batched.
    t_ref = jnp.ones((jacs.shape[2],), jnp.float64)
    square = jax.jit(jax.vmap(solver.newton_step))(jacs[:, :, :-1], rs)
    augmented = jax.jit(jax.vmap(lambda j, r: solver.newton_and_tangent(j, r, t_ref)))(jacs, rs)
    return jax.tree_util.tree_leaves((square, augmented))


@pytest.mark.parametrize("n", [3, 10])
def test_the_gauss_jordan_loop_is_the_written_out_elimination_bit_for_bit(n):
    # GaussJordan(loop=True), what the tracker's start and end game use, gives the values
    # of the written-out elimination exactly: on random, singular (a zero matrix, a zero
    # column) and non-finite matrices, under vmap and jit, for both of its systems.
    written, loop = GaussJordan(), GaussJordan(loop=True)
    assert written.compact() == loop and AutoLinearSolver().compact().resolve(9) == loop
    jacs = jax.random.normal(jax.random.PRNGKey(n), (32, n, n + 1))
    jacs = jacs.at[0].set(0.0).at[1, :, 0].set(0.0).at[2, 1].set(jnp.inf)
    rs = jax.random.normal(jax.random.PRNGKey(n + 1), (32, n))
    for u, v in zip(_both_systems(written, jacs, rs), _both_systems(loop, jacs, rs)):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_the_gauss_jordan_loop_compiles_to_one_column_whatever_the_size():
    # Its program (before XLA's optimisations) has the same size for 4 and for 20 unknowns,
    # where the written-out elimination grows with the size; both solve.
    def size_of(n, loop):
        m = jax.ShapeDtypeStruct((n, n), jnp.float64)
        r = jax.ShapeDtypeStruct((n,), jnp.float64)
        step = GaussJordan(loop=loop).newton_step
        return len(jax.jit(step).lower(m, r).as_text().splitlines())

    assert abs(size_of(20, True) - size_of(4, True)) <= 4
    assert size_of(20, False) > 3 * size_of(4, False)
    for n in (4, 20):
        m = jax.random.normal(jax.random.PRNGKey(n), (n, n))
        r = jax.random.normal(jax.random.PRNGKey(n + 1), (n,))
        x, rcond = jax.jit(GaussJordan(loop=True).newton_step)(m, r)
        np.testing.assert_allclose(np.asarray(m @ x), np.asarray(r), atol=1e-10)
        assert 0 < float(rcond) <= 1
