"""Problem 2 under scaling and the bounded homotopy (issue 11): scaled and unscaled roots,
bounded curves, the `at_bound` code, and the paper's map kept as it was."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._solve import _plan, _polished

from .helpers import EXAMPLE3_PROGRAMS


@pytest.fixture(scope="module")
def example3():
    return dh.example3()


def test_derived_scaling_is_the_problems_own(example3):
    problem, args = example3
    scaling = problem.scaling(args)
    # Example 3: links (10, 10, 2), target velocity (10, 10): V = 10 m/s, l = 10 m, tau = 1 s,
    # cost rate = phi at |qdot| = |v_t| = 200.
    assert scaling.speed == pytest.approx(10.0)
    assert scaling.length == pytest.approx(10.0)
    assert scaling.time == pytest.approx(1.0)
    assert scaling.cost == pytest.approx(200.0)
    # A faster target gives proportionally larger velocity units and a shorter time unit.
    fast = dict(args, v=2.0 * args["v"])
    faster = problem.scaling(fast)
    assert faster.speed == pytest.approx(20.0)
    assert faster.time == pytest.approx(0.5)
    np.testing.assert_allclose(np.asarray(faster.unknowns[:5]), 20.0)


def test_scaled_residual_is_a_change_of_units(example3):
    problem, args = example3
    scaling = problem.scaling(args)
    w = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, problem.num_unknowns) * 10)
    w = w.at[-1].set(1.3)
    scaled = scaling.scaled_residual(problem, scaling.to_scaled(w), args)
    np.testing.assert_allclose(
        np.asarray(scaled) * np.asarray(scaling.equations),
        np.asarray(problem.residual(w, args)),
        rtol=1e-13,
        atol=1e-12,
    )


def test_scaling_rejects_bad_units():
    with pytest.raises(ValueError, match="finite and > 0"):
        dh.Scaling(jnp.array([1.0, -1.0]), jnp.ones(2))
    with pytest.raises(ValueError, match="same length"):
        dh.Scaling(jnp.ones(2), jnp.ones(3))
    with pytest.raises(ValueError, match="t_min < t_max"):
        dh.Bounds(t_min=2.0, t_max=1.0)


def test_solve_rejects_bad_plans(example3):
    problem, args = example3
    with pytest.raises(ValueError, match="homotopy must be"):
        dh.solve(problem, args, homotopy="newton")
    with pytest.raises(ValueError, match="bounded homotopy only"):
        dh.solve(problem, args, homotopy="fixed-point", bounds=dh.Bounds())
    with pytest.raises(ValueError, match="unknowns"):
        dh.solve(problem, args, scaling=dh.Scaling.identity(3))


def _toy(root):
    # F(w) = w - root: one root; the region is the box |w_i| <= 1.
    region = dh.Region(jnp.zeros(2), jnp.ones(2), jnp.zeros(2, bool), width=1.0)
    hom = dh.BoundedHomotopy(lambda w, args: w - args, region)
    return hom, jnp.asarray(root, jnp.float64)


def test_bound_code_when_the_root_is_outside_the_region():
    hom, far = _toy([10.0, -10.0])
    r = dh.track(None, jnp.array([0.2, 0.1]), far, homotopy=hom)
    assert dh.RESULTS[r.result] == dh.RESULTS[dh.RESULTS.at_bound]
    assert not bool(r.succeeded)
    # The answer is a verified zero of the bounded map, in the shell, not a root of F.
    assert float(jnp.linalg.norm(hom.bounded_map(r.value, far))) <= 1e-10
    sigma = float(hom.region.weight(r.value))
    assert 0 < sigma < 1
    assert float(jnp.linalg.norm(r.value - far)) > 1.0


def test_interior_root_is_successful():
    hom, near = _toy([0.5, -0.25])
    r = dh.track(None, jnp.array([0.2, 0.1]), near, homotopy=hom)
    assert bool(r.succeeded)
    np.testing.assert_allclose(np.asarray(r.value), [0.5, -0.25], atol=1e-12)


def test_region_log_coordinate_never_reaches_zero():
    region = dh.Region(jnp.array([0.0, 2.0]), jnp.array([1.0, 4.0]), jnp.array([False, True]))
    assert float(region.weight(jnp.array([0.0, 2.0]))) == 0.0
    assert float(region.weight(jnp.array([0.0, 7.9]))) == 0.0  # 2 * 4 = 8 is the edge
    assert 0 < float(region.weight(jnp.array([0.0, 12.0]))) < 1
    assert float(region.weight(jnp.array([0.0, 0.0]))) == 1.0
    assert float(region.weight(jnp.array([0.0, -1.0]))) == 1.0


# Example 3 as `reproduce --quick` (in tests/test_cli.py, with 8 anchors) and notebook 04
# (with the tests' 8 anchors) track it: 8 anchors, every step recorded. The tests that
# track it share one xdist group, so its programs are compiled once and then read from the
# compile cache.
RECORDED = dataclasses.replace(dh.BOUNDED_OPTIONS, record=dh.BOUNDED_OPTIONS.max_steps)


@pytest.mark.slow
@pytest.mark.xdist_group(EXAMPLE3_PROGRAMS)
def test_bounded_curve_on_example3_stays_bounded_and_ends_verified(example3):
    problem, args = example3
    key = jax.random.PRNGKey(0)
    report = dh.solve(problem, args, num_anchors=8, key=key, solver=RECORDED, classify=False)
    assert report.homotopy == "bounded" and report.scaling is not None
    assert report.reached >= 1 and report.reached + report.at_bound == 8
    codes = set(report.track.result_names())
    assert codes <= {"successful", "at_bound"}
    plan = _plan(problem, args, "auto", "auto", None)
    curve = report.track.curve
    for lane in range(8):
        count = int(curve.count[lane])
        # The recorded curve comes back in the unknowns' own units; the region is in scaled
        # units.
        ws = plan.to_scaled(np.asarray(curve.w[lane, :count]))
        sigma = np.asarray(jax.vmap(plan.homotopy.region.weight)(ws))
        # Every point of every curve, whatever its end, lies inside the outer edge of the
        # shell.
        assert np.all(sigma < 1.0), (lane, sigma.max())
    for s in report.solutions:
        assert s.residual <= 1e-10 and s.t_f > 0
        w = jnp.asarray(s.w)
        assert float(jnp.linalg.norm(problem.residual(w, args))) <= 1e-10
    # Roots found in scaled units are roots of the unscaled residual: Newton's method on
    # F itself, started there, stays there.
    root = jnp.asarray(report.solutions[0].w)

    @jax.jit
    def newton(w):
        jac = jax.jacfwd(problem.residual)(w, args)
        return w - jnp.linalg.solve(jac, problem.residual(w, args))

    w = root
    for _ in range(3):
        w = newton(w)
    np.testing.assert_allclose(w, root, rtol=1e-8)


def test_problem1_default_is_the_papers_map_unchanged():
    problem, args = dh.example1()
    anchors = dh.draw_anchors(problem, 16, jax.random.PRNGKey(3))
    report = dh.solve(problem, args, anchors=anchors, classify=False)
    assert report.homotopy == "fixed-point" and report.scaling is None
    direct = dh.track_batch(problem.residual, anchors, args)
    np.testing.assert_array_equal(np.asarray(report.track.value), np.asarray(direct.value))
    np.testing.assert_array_equal(
        np.asarray(report.track.stats["num_jac"]), np.asarray(direct.stats["num_jac"])
    )
    assert report.to_dict()["homotopy"] == "fixed-point"


def test_fixed_point_map_reproduces_the_example1_curves_of_before():
    # Recorded with the tracker as it was before the bounded homotopy and the orientation
    # check (commit ee942b6): the same steps and Jacobians, and the same curves to rounding.
    problem, args = dh.example1()
    anchors = dh.draw_anchors(problem, 4, jax.random.PRNGKey(11))
    r = dh.track_batch(problem.residual, anchors, args, solver=dh.NormalFlow(record=200))
    np.testing.assert_array_equal(np.asarray(r.stats["num_steps"]), [14, 13, 13, 11])
    np.testing.assert_array_equal(np.asarray(r.stats["num_jac"]), [36, 39, 34, 30])
    np.testing.assert_allclose(
        np.asarray(r.stats["arclength"]),
        [4.482126729744691, 6.432228711488572, 4.893489817905703, 3.25518108587986],
        rtol=1e-10,
    )
    np.testing.assert_allclose(
        np.nansum(np.asarray(r.curve.alpha), axis=1),
        [4.757301554550534, 3.8505981633299067, 4.431526789604046, 3.6988614903390657],
        rtol=1e-9,
    )
    np.testing.assert_allclose(np.asarray(r.value)[:, -1], 0.9769463696466911, rtol=1e-12)


@pytest.mark.slow
@pytest.mark.xdist_group(EXAMPLE3_PROGRAMS)
def test_bound_code_on_a_docking_with_no_root_within_the_horizon(example3):
    # A horizon of 0.05-0.2 s: docking with the target 24 m away at 10 m/s is not possible
    # that fast at any cost this map can balance, so every curve ends at a bound.
    problem, args = example3
    bounds = dh.Bounds(t_min=0.05, t_max=0.2)
    low, high = problem.scaled_anchor_box()
    low[-1], high[-1] = 0.06, 0.15
    scaling = problem.scaling(args)
    box = (np.asarray(scaling.from_scaled(low)), np.asarray(scaling.from_scaled(high)))
    report = dh.solve(
        problem,
        args,
        num_anchors=8,
        key=jax.random.PRNGKey(1),
        anchor_box=box,
        bounds=bounds,
        solver=RECORDED,  # the program of the test above (the bounds are data, not code)
        classify=False,
    )
    assert report.at_bound >= 6
    assert report.results["at_bound"] == report.at_bound
    horizon = bounds.horizon(scaling)
    for s in report.solutions:  # any root reported lies inside the horizon
        assert horizon[0] <= s.t_f <= horizon[1]
    # Each answer at a bound lies in the shell around the region, and is a zero of the
    # bounded map (its fresh residual), not a root of F.
    plan = _plan(problem, args, "auto", "auto", bounds)
    bound = np.asarray(report.track.result_names()) == "at_bound"
    w_scaled = plan.to_scaled(np.asarray(report.track.value)[bound])
    sigma = np.asarray(jax.vmap(plan.homotopy.region.weight)(w_scaled))
    assert np.all((sigma > 0) & (sigma < 1))
    assert np.all(np.asarray(report.track.residual)[bound] <= 1e-10)
    f = np.asarray(jax.vmap(problem.residual, (0, None))(report.track.value[bound], args))
    assert np.all(np.linalg.norm(f, axis=1) > 1e-6)
    # Polishing these answers (as `solve` does after tracking a cheaper map) keeps each at
    # its bound: the Newton steps stay on the bounded map, and the code follows the region.
    polished = _polished(plan, report.track, plan.to_scaled(report.track.value), RECORDED)
    np.testing.assert_array_equal(polished.result_names(), report.track.result_names())
    moved = np.abs(np.asarray(polished.value) - np.asarray(report.track.value))
    assert np.all(moved[bound] <= 1e-8 * (1 + np.abs(np.asarray(report.track.value)[bound])))
    extra = np.asarray(polished.stats["num_jac"]) - np.asarray(report.track.stats["num_jac"])
    assert np.all(extra[bound] >= 1) and np.all(polished.residual[bound] <= 1e-10)
