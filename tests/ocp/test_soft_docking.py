"""Soft docking with accelerations: the Euler–Poisson equations, the closed form of the mix,
the residual's roots against direct collocation (CasADi + IPOPT), Problem 2 as a genuine
optimum, and the continuation c → 0 to the first-order optimum."""

import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._ocp._euler_poisson import poisson_flow

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from benchmarks._collocation import collocate, unknowns_from_collocation  # noqa: E402

jax.config.update("jax_enable_x64", True)

# On N = 25 Hermite–Simpson intervals the collocation's cost differs from N = 200's by 1.5e-8
# (relative) and t_f by 3e-10 for Problem 1 of Example 1 (benchmarks/bench_soft_docking.py,
# the cost converging as h⁴); 1e-6 leaves a margin of 60 over that error, while the next root
# of the same problem costs 7 times as much.
MESH = 25
MESH_RTOL = 1e-6


def test_closed_form_matches_autodiff_and_diffrax():
    # The mix's q⁗, its inverse from the momenta, and its closed-form extremal with the
    # boundary-term cost, against the general autodiff expressions and their diffrax
    # integration (rtol 1e-10), forwards and backwards in time.
    mix = dh.EulerPoisson(dh.SpeedAccelerationMix(1.0, 0.5))
    fn = lambda q, qd, qdd, a: qd @ qd + 0.5 * qdd @ qdd
    general = dh.EulerPoisson(dh.FunctionAccelerationLagrangian(fn))
    x = jax.random.normal(jax.random.PRNGKey(1), (4, 3))
    np.testing.assert_allclose(
        general.general_fourth_derivative(*x, None), mix.fourth_derivative(*x, None), atol=1e-12
    )
    p1, p2 = general.momenta(*x, None)
    for eqs in (mix, general):
        qdd, qddd = eqs.from_momenta(x[0], x[1], p1, p2, None)
        np.testing.assert_allclose(qdd, x[2], atol=1e-12)
        np.testing.assert_allclose(qddd, x[3], atol=1e-12)
    flow = jax.jit(lambda t: poisson_flow(dh.Shooting(), general, *x, t, None))
    for t in (1.7, -0.9):
        a, ok_a = poisson_flow(dh.Shooting(), mix, *x, t, None)
        b, ok_b = flow(t)
        assert bool(ok_a) and bool(ok_b)
        for u, v in zip(a, b):
            np.testing.assert_allclose(u, v, rtol=1e-8, atol=1e-8)
    # c₁ = 0 (the acceleration norm): the series branch gives the cubic exactly.
    cubic, _ = poisson_flow(dh.Shooting(), dh.EulerPoisson(dh.AccelerationNorm()), *x, 2.0, None)
    q0, v0, a0, j0 = x
    np.testing.assert_allclose(cubic.q, q0 + 2 * v0 + 2 * a0 + 8 / 6 * j0, rtol=1e-13)
    np.testing.assert_allclose(cubic.cost, 2 * (a0 @ a0) + 4 * (a0 @ j0) + 8 / 3 * (j0 @ j0))


def _newton(problem, args, w, c=None):
    # Newton on the package's residual, c (the acceleration weight) an argument of one
    # compiled program.
    def residual(w_, c_):
        p = problem if c_ is None else with_c(problem, c_)
        r = p.residual(w_, args)
        return r, r

    # The residual and its Jacobian from one compiled program.
    step = jax.jit(jax.jacfwd(residual, has_aux=True))
    for _ in range(20):
        jac, r = step(w, c)
        if np.linalg.norm(r) < 1e-11:
            break
        w = w - jnp.linalg.solve(jac, r)
    return w


def with_c(problem, c):
    return eqx.tree_at(lambda p: p.lagrangian.acceleration_weight, problem, c)


@pytest.fixture(scope="module")
def roots():
    # Problems 1 and 2 of Example 2's target (c = 1): collocation on a small mesh, then
    # Newton on the package's residual from the collocation's end state.
    out = {}
    for kind in (1, 2):
        problem, args = dh.soft_docking_example(1.0, kind, 2)
        colloc = collocate(
            args,
            kind=kind,
            match=problem.match,
            match_velocity=problem.match_velocity,
            intervals=MESH,
        )
        assert colloc["success"], colloc["status"]
        w = _newton(problem, args, unknowns_from_collocation(problem, args, colloc))
        out[kind] = (problem, args, w, colloc)
    return out


@pytest.mark.parametrize("kind", [1, 2])
def test_root_agrees_with_collocation(roots, kind):
    problem, args, w, colloc = roots[kind]
    assert float(jnp.linalg.norm(problem.residual(w, args))) < 1e-9
    assert bool(problem.admissible(w, args))
    t_f, cost = float(w[-1]), float(problem.cost(w, args))
    assert abs(t_f - colloc["t_f"]) < MESH_RTOL * t_f
    assert abs(cost - colloc["cost"]) < MESH_RTOL * cost
    # The extremal meets the target: the pose (and velocity) of the trajectory at t_f.
    traj = problem.trajectory(w, args, 11)
    match = np.asarray(problem.match)
    target = np.asarray(problem.target(traj.ts[-1], args))
    np.testing.assert_allclose(np.asarray(traj.r[-1])[match], target[match], atol=1e-8)
    assert abs(float(traj.cost[-1]) - cost) < 1e-9 * cost


def test_problem2_is_a_genuine_optimum(roots):
    # The velocity change costs something: Problem 2 is strictly dearer than Problem 1 on the
    # same target, and its root is a minimum of the cost on the constraint set.
    p1, args1, w1, _ = roots[1]
    p2, args2, w2, _ = roots[2]
    cost1, cost2 = float(p1.cost(w1, args1)), float(p2.cost(w2, args2))
    assert cost2 > 1.05 * cost1
    assert p2.classify(w2, args2) == "minimum"


@pytest.mark.slow
def test_limit_c_to_zero_is_first_order(roots):
    # As c → 0 the boundary layers' cost vanishes like √c: continued in c (Newton from the
    # root at the c before, c = 1 to 0.01, one compiled step), Problem 1's cost on Example
    # 2's target falls towards the first-order (straight-line) optimum of the same target.
    # The same continuation tracked by arc length (a CustomHomotopy in c) is
    # benchmarks/bench_soft_docking.py's; this test checks the limit it reaches.
    problem, args, w, _ = roots[1]
    cs = 100.0 ** -np.linspace(0.0, 1.0, 9)
    costs = []
    for c in cs:
        w = _newton(problem, args, w, jnp.asarray(c))
        p = with_c(problem, jnp.asarray(c))
        assert float(jnp.linalg.norm(p.residual(w, args))) < 1e-8, c
        costs.append(float(p.cost(w, args)))
    first = problem.first_order_analogue()
    u = problem.split(w)
    # The first-order root near the soft one: Newton from its straight line.
    w_fo = _newton(first, args, first.join(u.q_f / u.t_f, jnp.zeros(3), jnp.zeros(0), u.t_f))
    assert float(jnp.linalg.norm(first.residual(w_fo, args))) < 1e-9
    gaps = np.array(costs) - float(first.cost(w_fo, args))
    assert np.all(gaps > 0) and np.all(np.diff(gaps) < 0), gaps
    # gap ≈ a√c + b c: from c = 1 to 0.01 it falls by 29 (measured, tracked); a gap that
    # did not vanish would fall by about 1, one like √c by 10, one like c by 100.
    assert 10.0 < gaps[0] / gaps[-1] < 60.0, gaps


def test_bad_input_is_a_clear_value_error():
    for kwargs in ({"c": -1.0}, {"c": float("nan")}, {"problem": 3}, {"example": 4}):
        with pytest.raises(ValueError, match="soft_docking_example"):
            dh.soft_docking_example(**kwargs)
    with pytest.raises(ValueError, match="acceleration_weight"):
        dh.SpeedAccelerationMix(1.0, 0.0)
    with pytest.raises(ValueError, match="kind must be 1 or 2"):
        dh.SoftDockingProblem(dh.PlanarManipulator(3), dh.LinearTarget(), kind=3)
