"""The paper's examples: roots, their costs, the rank report of Example 2, the weighted φ."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import dockhomotopy as dh
from dockhomotopy._examples import (
    example1,
    example1_args,
    example2,
    example3,
    weighted_example,
)
from dockhomotopy._ocp import TrivialDockingProblem, independent_problem, terminal_rank

jax.config.update("jax_enable_x64", True)


def newton(problem, args, w0, iters=8):
    """Plain Newton from one start, returning the last iterate and ‖F‖ there."""
    residual = jax.jit(problem.residual)
    jac = jax.jit(jax.jacfwd(problem.residual))
    w = jnp.asarray(w0)
    for _ in range(iters):
        r = residual(w, args)
        if not np.all(np.isfinite(r)) or np.linalg.norm(r) < 1e-12:
            break
        w = w - jnp.linalg.solve(jac(w, args), r)
    return w, float(np.linalg.norm(residual(w, args)))


# ---------------------------------------------------------------- Example 1


@pytest.fixture(scope="module")
def example1_roots():
    # Damped Newton from 256 random starts, both β with one compiled solver (β is in args).
    problem, _ = example1()
    low, high = problem.default_anchor_box()
    starts = jnp.asarray(np.random.default_rng(0).uniform(low, high, (256, problem.num_unknowns)))

    @jax.jit
    def solve(args):
        def one(w0):
            def body(_, w):
                r = problem.residual(w, args)
                dw = jnp.linalg.solve(jax.jacfwd(problem.residual)(w, args), r)
                size = jnp.linalg.norm(dw)
                dw = jnp.where(size > 2.0, dw * 2.0 / size, dw)
                return jnp.where(jnp.all(jnp.isfinite(dw)), w - dw, w)

            w = jax.lax.fori_loop(0, 60, body, w0)
            return w, jnp.linalg.norm(problem.residual(w, args)), problem.cost(w, args)

        return jax.vmap(one)(starts)

    return problem, {beta: solve(example1_args(beta)) for beta in (45.0, -135.0)}


@pytest.mark.parametrize(
    "beta, t_f, cost", [(45.0, 0.976946, 3.32439), (-135.0, 0.717616, 11.64756)]
)
def test_example1_lowest_cost_root(example1_roots, beta, t_f, cost):
    problem, roots = example1_roots
    ws, res, costs = (np.asarray(x) for x in roots[beta])
    ok = (res <= 1e-10) & (ws[:, -1] > 0)
    assert ok.sum() >= 20
    best = np.argmin(np.where(ok, costs, np.inf))
    np.testing.assert_allclose(ws[best, -1], t_f, atol=1e-5)
    np.testing.assert_allclose(costs[best], cost, rtol=1e-5)
    args = example1_args(beta)
    assert problem.classify(jnp.asarray(ws[best]), args) == "minimum"
    # It is the cheapest motion: every other converged root with t_f > 0 costs more.
    assert np.all(costs[ok] >= costs[best] - 1e-9)


def test_example1_classify_finds_saddles(example1_roots):
    problem, roots = example1_roots
    ws, res, costs = (np.asarray(x) for x in roots[45.0])
    ok = (res <= 1e-10) & (ws[:, -1] > 0)
    kinds = {problem.classify(jnp.asarray(w), example1_args(45.0)) for w in ws[ok][:40]}
    assert "minimum" in kinds and "saddle" in kinds


@pytest.fixture(scope="module")
def example1_tracked():
    problem, _ = example1()
    low, high = problem.default_anchor_box()
    anchors = jnp.asarray(np.random.default_rng(1).uniform(low, high, (256, problem.num_unknowns)))
    out = {}
    for beta in (45.0, -135.0):
        args = example1_args(beta)
        out[beta] = (args, dh.track_batch(problem.residual, anchors, args))
    return problem, out


@pytest.mark.parametrize("beta, t_f", [(45.0, 0.976946), (-135.0, 0.717616)])
def test_example1_tracker_reaches_alpha_one(example1_tracked, beta, t_f):
    problem, out = example1_tracked
    args, result = out[beta]
    success = np.asarray(result.succeeded)
    assert success.mean() >= 0.99
    ws = jnp.asarray(np.asarray(result.value)[success])
    residuals = np.linalg.norm(np.asarray(jax.vmap(problem.residual, (0, None))(ws, args)), axis=1)
    assert np.all(residuals <= 1e-10)
    costs = np.asarray(jax.vmap(problem.cost, (0, None))(ws, args))
    costs = np.where(np.asarray(ws)[:, -1] > 0, costs, np.inf)
    np.testing.assert_allclose(np.asarray(ws)[np.argmin(costs), -1], t_f, atol=1e-5)


# ---------------------------------------------------------------- Example 2


@pytest.fixture(scope="module")
def example2_square():
    problem, args = example2(independent=False)
    trivial = TrivialDockingProblem(problem)
    low, high = trivial.default_anchor_box()
    starts = np.random.default_rng(0).uniform(low, high, (32, trivial.num_unknowns))
    z, res = trivial.solve(starts, args)
    ok = np.asarray(res) <= 1e-10
    return problem, trivial, args, np.asarray(z)[ok]


def test_example2_square_system_is_rank_deficient(example2_square):
    problem, trivial, args, roots = example2_square
    assert problem.is_trivial and len(roots) >= 3
    for z in roots[:3]:
        report = terminal_rank(problem, z[:-1], z[-1], args)
        assert report.num_conditions == 6 and report.rank == 5 and not report.full
        assert report.dependent == ("G[psi]",)
        assert report.singular_values[-1] < 1e-12 < 1e-2 < report.singular_values[-2]
        reduced = independent_problem(problem, report)
        assert reduced.match == (0, 1, 2) and reduced.match_velocity == (0, 1)
    # A continuum: the solutions found do not share one final time.
    assert np.ptp(roots[:, -1]) > 0.5


def test_example2_independent_conditions_select_optimum(example2_square):
    square, trivial, args, _ = example2_square
    problem, args = example2()
    assert problem.num_unknowns == 11 and not problem.is_trivial
    w0 = [0.8797, 16.8958, -3.2199, 2.9337, 1.0, 9.32, 59.41, -49.29, -14.95, -50.65, 1.9771]
    w, res = newton(problem, args, w0)
    assert res <= 1e-10
    np.testing.assert_allclose(w[-1], 1.977103, atol=1e-5)
    cost = float(problem.cost(w, args))
    np.testing.assert_allclose(cost, 605.4226, rtol=1e-6)
    assert problem.classify(w, args) == "minimum"
    report = terminal_rank(problem, w[:5], w[-1], args)
    assert report.full and report.rank == 5
    # Moving along the family of the square system (t_f pinned) costs more on either side.
    for t_f in (w[-1] - 0.1, w[-1] + 0.1):
        pinned = jax.jit(lambda v, t_f=t_f: trivial.residual(jnp.append(v, t_f), args))
        pinned_jac = jax.jit(jax.jacfwd(pinned))
        v = w[:5]
        for _ in range(10):
            jac = pinned_jac(v)
            v = v - jnp.linalg.lstsq(jac, pinned(v))[0]
        assert np.linalg.norm(pinned(v)) <= 1e-10
        assert float(trivial.cost(jnp.append(v, t_f), args)) > cost + 1.0


# ---------------------------------------------------------------- Example 3


def test_example3_root():
    problem, args = example3()
    w0 = [0.4774, 5.8104, 4.6052, -3.5066, -7.6330, -7.441, 19.370, 12.800, -11.814, 1.5245]
    w, res = newton(problem, args, w0)
    assert res <= 1e-10
    np.testing.assert_allclose(w[-1], 1.524527, atol=1e-5)
    np.testing.assert_allclose(problem.cost(w, args), 191.7197, rtol=1e-6)
    assert problem.classify(w, args) == "minimum"


# ---------------------------------------------------------------- weighted φ, Problem 2


def _weighted_ode(t, y):
    # Independent of the package: φ = q̇ᵀ M q̇, M = I + diag(0, 0, cos²θ), by hand:
    # (1 + cos²θ) θ̈ = sin θ cos θ θ̇², base coordinates unaccelerated.
    q, qd = y[:5], y[5:10]
    s, c = np.sin(q[2:]), np.cos(q[2:])
    acc = np.concatenate([[0.0, 0.0], s * c * qd[2:] ** 2 / (1 + c**2)])
    phi = qd @ qd + np.sum(c**2 * qd[2:] ** 2)
    return np.concatenate([qd, acc, [phi]])


def test_weighted_problem2_root_verified_independently():
    problem, args = weighted_example()
    args = dict(args, r0=jnp.array([21.0, 1.0, 0.0]), v=jnp.array([1.0, 1.0, 0.0]))
    # Start: the constrained minimiser over extremals (SLSQP in (q̇(0), t_f)), rounded.
    w0 = [2.1679, 1.5336, 0.07928, -0.1135, 0.3956, 6.667, 0.1223, -21.13, 26.69, 9.0645]
    w, res = newton(problem, args, w0)
    assert res <= 1e-10
    assert problem.classify(w, args) == "minimum"
    qdot0, _, _, t_f = problem.split(w)
    sol = solve_ivp(
        _weighted_ode,
        (0.0, float(t_f)),
        np.concatenate([np.zeros(5), np.asarray(qdot0), [0.0]]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    q_f, qd_f, cost = sol.y[:5, -1], sol.y[5:10, -1], sol.y[10, -1]
    # The extremal is curved, not a straight line.
    assert np.max(np.abs(q_f - np.asarray(qdot0) * float(t_f))) > 0.1
    lengths = np.array([10.0, 10.0, 2.0])
    x = q_f[0] + lengths @ np.cos(q_f[2:])
    y = q_f[1] + lengths @ np.sin(q_f[2:])
    xd = qd_f[0] - lengths @ (np.sin(q_f[2:]) * qd_f[2:])
    yd = qd_f[1] + lengths @ (np.cos(q_f[2:]) * qd_f[2:])
    target = np.array([21.0, 1.0]) + np.array([1.0, 1.0]) * float(t_f)
    np.testing.assert_allclose([x, y], target, atol=1e-7)
    np.testing.assert_allclose([xd, yd], [1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(cost, problem.cost(w, args), rtol=1e-8)
