"""The normal-flow tracker against HOMPACK90's published runs and on curves with every kind of
ending."""

import unittest.mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy import _batch
from tests.helpers import BROWN50_PROGRAMS, brown

HOMPACK = dh.NormalFlow(rtol=5e-5, atol=5e-5, answer_rtol=1e-10, answer_atol=1e-10)


LINEAR_SOLVERS = [dh.GaussJordan(), dh.LU(), dh.QR()]


@pytest.mark.parametrize("linear_solver", [dh.AutoLinearSolver(), *LINEAR_SOLVERS], ids=repr)
def test_brown_5_matches_hompack90(linear_solver):
    # HOMPACK90's FIXPNF on this problem: arc length 2.676, 19 Jacobian evaluations.
    opts = dh.NormalFlow(rtol=5e-5, atol=5e-5, linear_solver=linear_solver)
    r = dh.track(brown, jnp.zeros(5), solver=opts)
    assert bool(r.succeeded)
    assert r.result == dh.RESULTS.successful
    np.testing.assert_allclose(np.asarray(r.value), np.ones(5), atol=1e-10)
    assert float(r.alpha) == 1.0
    assert float(r.residual) <= 1e-10
    assert abs(float(r.stats["arclength"]) - 2.676) <= 0.005 * 2.676
    assert int(r.stats["num_jac"]) <= 2 * 19


@pytest.mark.parametrize("chords", [0, 1, 3])
def test_end_game_with_and_without_chord_iterations(chords):
    # Newton from the interpolated point at alpha = 1 (0, the default) or after shrinking
    # the bracket on the curve first: the same verified root and arc length.
    opts = dh.NormalFlow(rtol=5e-5, atol=5e-5, endgame_chords=chords)
    r = dh.track(brown, jnp.zeros(5), solver=opts)
    assert bool(r.succeeded) and float(r.residual) <= 1e-10
    np.testing.assert_allclose(np.asarray(r.value), np.ones(5), atol=1e-10)
    assert abs(float(r.stats["arclength"]) - 2.676) <= 0.005 * 2.676


@pytest.mark.xdist_group(BROWN50_PROGRAMS)
@pytest.mark.parametrize("n", [5, 50])
def test_estimated_convergence_saves_the_confirming_iteration(n):
    # HOMPACK's test ("step", the default) and the error estimate track the same curve to
    # the same root; the estimate stops a corrector an iteration earlier where the
    # contraction shows that the new point is already within the tolerance.
    runs = {
        test: dh.track(
            brown, jnp.zeros(n), solver=dh.NormalFlow(rtol=5e-5, atol=5e-5, corrector_test=test)
        )
        for test in ("step", "estimate")
    }
    for r in runs.values():
        assert bool(r.succeeded) and float(r.residual) <= 1e-10
        np.testing.assert_allclose(np.asarray(r.value), np.ones(n), atol=1e-9)
    step, estimate = runs["step"], runs["estimate"]
    # The orientation check may reject one more step of the estimate's slightly different
    # points (Brown n = 50 turns sharply near its start).
    assert abs(int(estimate.stats["num_steps"]) - int(step.stats["num_steps"])) <= 1
    assert abs(float(estimate.stats["arclength"]) - float(step.stats["arclength"])) <= 1e-4 * float(
        step.stats["arclength"]
    )
    if n == 5:
        assert int(estimate.stats["num_jac"]) < int(step.stats["num_jac"])
    else:
        # On Brown n = 50 the orientation check rejects one step of the estimate's points at
        # the sharp turn near the start: two Jacobians more, not fewer.
        assert int(estimate.stats["num_jac"]) <= int(step.stats["num_jac"]) + 2


@pytest.mark.xdist_group(BROWN50_PROGRAMS)
def test_brown_50_within_twice_hompack90():
    r = dh.track(brown, jnp.zeros(50), solver=HOMPACK)
    assert bool(r.succeeded)
    np.testing.assert_allclose(np.asarray(r.value), np.ones(50), atol=1e-9)
    assert int(r.stats["num_jac"]) <= 2 * 45


# Brown's function, n = 10: anchor 3410 of 32768 drawn from U[-0.5, 0.5]^10 with PRNGKey(0).
# The end game's 8th and last Newton step is the one that lands on the root (1, ..., 1), at
# residual 3e-13, so the step test never passed and the path was called `endgame_failed`.
BROWN10_LANDED_ON_LAST_STEP = [
    -0.4307831883247464, 0.11181175498786344, -0.2718582349515666, -0.1250522314831648,
    0.27481864293621183, 0.11727754408115842, 0.02562720853540723, 0.34737455071337897,
    0.09793658365073954, 0.25492578322337844,
]  # fmt: skip


def test_a_landing_whose_fresh_residual_passes_is_a_success():
    r = dh.track(brown, jnp.asarray(BROWN10_LANDED_ON_LAST_STEP))
    assert r.result == dh.RESULTS.successful and bool(r.succeeded)
    assert float(r.residual) <= 1e-10
    np.testing.assert_allclose(np.asarray(r.value), np.ones(10), atol=1e-12)


@pytest.mark.slow
def test_a_failed_landing_is_tried_again():
    # One Newton iteration at alpha = 1 stops at residual 1e-6 (it was `endgame_failed`);
    # the second try, with chord iterations on the curve first, lands. In a batch the
    # failed lanes are landed again on their own: the same result, lane by lane.
    opts = dh.NormalFlow(endgame_iters=1)
    single = dh.track(brown, jnp.zeros(5), solver=opts)
    assert single.result == dh.RESULTS.successful and float(single.residual) <= 1e-10
    np.testing.assert_allclose(np.asarray(single.value), np.ones(5), atol=1e-10)
    anchors = jax.random.uniform(jax.random.PRNGKey(1), (20, 5), minval=-1, maxval=1)
    anchors = anchors.at[0].set(0.0)
    batch = dh.track_batch(brown, anchors, solver=opts, width=8)
    assert batch.counts()["successful"] == 20
    for i in (0, 7, 19):
        one = single if i == 0 else dh.track(brown, anchors[i], solver=opts)
        np.testing.assert_allclose(np.asarray(batch.value[i]), np.asarray(one.value), atol=1e-12)
        assert int(batch.stats["num_jac"][i]) == int(one.stats["num_jac"])


def cubic(x, args):
    # (x - 1)(x - 2)(x - 3) - 0.5: one real root near 3.19, and a hump that folds the curve.
    return x**3 - 6 * x**2 + 11 * x - 6.5


def test_the_landing_shape_is_that_of_the_end_game():
    # `NormalFlow.landing_shape` spares a batch a trace of the end game: it must give what
    # tracing `land` gives, leaf for leaf.
    solver = dh.NormalFlow()
    hom = dh.FixedPointHomotopy(brown)
    a = jnp.full(5, 0.3)
    state = solver.init(hom, a, None)
    traced = jax.eval_shape(lambda: solver.land(hom, a, None, state))
    given = solver.landing_shape(hom, a, None, state)
    assert jax.tree_util.tree_structure(given) == jax.tree_util.tree_structure(traced)
    for g, t in zip(jax.tree_util.tree_leaves(given), jax.tree_util.tree_leaves(traced)):
        assert (g.shape, g.dtype) == (t.shape, t.dtype)


def test_tracks_through_turning_points():
    r = dh.track(cubic, jnp.zeros(1), solver=dh.NormalFlow(record=100))
    assert bool(r.succeeded)
    assert abs(float(cubic(r.value, None)[0])) <= 1e-12
    count = int(r.curve.count)
    alpha = np.asarray(r.curve.alpha[:count])
    # Before the final landing, alpha rises and falls again: the curve turned back.
    inside = alpha[:-1]
    assert np.all(inside < 1.0)
    falls = np.flatnonzero(np.diff(inside) < 0)
    assert falls.size >= 1
    assert inside[falls[0]] < 1.0
    assert alpha[-1] == 1.0
    np.testing.assert_allclose(np.asarray(r.curve.s[count - 1]), float(r.stats["arclength"]))


def test_curve_record_lies_on_the_zero_curve():
    r = dh.track(cubic, jnp.zeros(1), solver=dh.NormalFlow(record=100))
    count = int(r.curve.count)
    hom = dh.FixedPointHomotopy(cubic)
    a = jnp.zeros(1)
    for y in np.asarray(r.curve.y[:count]):
        assert abs(float(hom(y[0], jnp.asarray(y[1:]), a, None)[0])) <= 1e-3
    assert np.all(np.isnan(np.asarray(r.curve.y[count:])))
    assert np.all(np.diff(np.asarray(r.curve.s[:count])) > 0)


def flip(w, args):
    # rho = (1 - 2 alpha) w - alpha: the curve from (0, 0) runs to infinity as alpha -> 1/2.
    return 1.0 - w


def nan_beyond(w, args):
    return jnp.where(w[0] > 0.5, jnp.nan, 1.0) * (w - 2.0)


def test_diverged_and_nonfinite_codes():
    assert dh.track(flip, jnp.zeros(1)).result == dh.RESULTS.diverged
    # With throw=True (not the default) a failed path raises with its code's message.
    with pytest.raises(Exception, match="running off to infinity"):
        dh.track(flip, jnp.zeros(1), throw=True)
    with pytest.raises(ValueError, match="`throw` must be True or False"):
        dh.track(flip, jnp.zeros(1), throw=1)
    r = dh.track(nan_beyond, jnp.zeros(1))
    assert r.result == dh.RESULTS.nonfinite
    assert not bool(r.succeeded)
    r = dh.track(lambda w, args: jnp.log(-1.0 - w**2), jnp.zeros(1))
    assert r.result == dh.RESULTS.nonfinite


@pytest.mark.parametrize("linear_solver", LINEAR_SOLVERS, ids=repr)
def test_rank_test_does_not_depend_on_the_scale_of_the_point(linear_solver):
    # The alpha column of the Jacobian, F(w) - (w - a), is as large as the anchor: from
    # 1e10 (1, 1) the pivot ratio was 1e-20 and the path ended `singular_jacobian` at step 0.
    opts = dh.NormalFlow(linear_solver=linear_solver)
    r = dh.track(lambda w, args: w - 1.0, 1e10 * jnp.ones(2), solver=opts)
    assert r.result == dh.RESULTS.successful
    np.testing.assert_allclose(np.asarray(r.value), [1.0, 1.0], atol=1e-10)
    # exp(w) - 2 from anchors where exp(a) reaches 1e17: 39 of these 64 lanes ended
    # `singular_jacobian` at step 0 (12 with "qr"). Every one is a regular root now.
    anchors = jax.random.uniform(jax.random.PRNGKey(0), (64, 3), minval=-40, maxval=40)
    batch = dh.track_batch(lambda w, args: jnp.exp(w) - 2.0, anchors, solver=opts)
    assert batch.counts()["singular_jacobian"] == 0
    assert batch.counts()["successful"] == 64


# Two proportional equations: rank 1 everywhere. The scale is `args` (an array, traced), so
# that one compiled tracker per linear solver serves every scale.
_PROPORTIONAL = dh.CustomHomotopy(
    lambda alpha, w, scale: scale * jnp.stack([w[0] + w[1] - alpha, 2 * (w[0] + w[1] - alpha)])
)


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_a_jacobian_without_full_rank_is_still_singular(scale):
    # Rank 1 whatever the scale of the map.
    for method in LINEAR_SOLVERS:
        opts = dh.NormalFlow(linear_solver=method)
        r = dh.track(None, jnp.zeros(2), jnp.asarray(scale), homotopy=_PROPORTIONAL, solver=opts)
        assert r.result == dh.RESULTS.singular_jacobian and int(r.stats["num_steps"]) == 0


def test_bad_lanes_do_not_stop_the_batch():
    # One map, three behaviours chosen by the anchor's sign pattern via args.
    def mixed(w, args):
        # Anchors with w1 > 10 follow `flip` (diverge); with w1 < -10 meet NaN; else w - 2.
        return jnp.where(w[1] > 10.0, 1.0 - w, w - 2.0) * jnp.where(w[1] < -10.0, jnp.nan, 1.0)

    anchors = jnp.array([[0.0, 0.0], [0.0, 20.0], [0.0, -20.0], [1.0, 1.0]])
    r = dh.track_batch(mixed, anchors, width=2, chunk=3)
    assert list(r.result_names()) == ["successful", "diverged", "nonfinite", "successful"]
    assert bool((r.result == dh.RESULTS.diverged)[1])
    np.testing.assert_array_equal(np.asarray(r.succeeded), [True, False, False, True])
    np.testing.assert_allclose(np.asarray(r.value[0]), [2.0, 2.0], atol=1e-12)
    counts = r.counts()
    assert counts["successful"] == 2 and counts["diverged"] == 1 and counts["nonfinite"] == 1


def test_lost_curve_and_restarts():
    # A user map whose curve from (0, 0) peaks at alpha = 1/2 and returns through alpha = 0.
    rho = dh.CustomHomotopy(lambda alpha, w, args: alpha - 0.5 * w * (2 - w))
    r = dh.track(None, jnp.zeros(1), homotopy=rho)
    assert r.result == dh.RESULTS.lost and int(r.stats["restarts"]) == 0
    r = dh.track(None, jnp.zeros(1), homotopy=rho, solver=dh.NormalFlow(restarts=2, record=50))
    assert r.result == dh.RESULTS.lost and int(r.stats["restarts"]) == 2
    # A restart goes back to the start point (0, a), and the record starts again there:
    # it holds the last run only, from s = 0 to the point where alpha fell below 0.
    np.testing.assert_array_equal(np.asarray(r.state.start.y), [0.0, 0.0])
    assert float(r.state.start.s) == 0.0
    count = int(r.curve.count)
    assert 2 < count < 50 and float(r.curve.s[0]) == 0.0 and float(r.curve.y[0, 0]) == 0.0
    assert float(r.curve.y[count - 1, 0]) < 0.0
    assert np.all(np.diff(np.asarray(r.curve.s[:count])) > 0)
    # Only the last run's arc length: the record's last point is where that run ended.
    np.testing.assert_allclose(float(r.curve.s[count - 1]), float(r.stats["arclength"]))


def test_custom_homotopy_tracks_the_same_curve():
    # The fixed-point map written by hand as a user map, the anchor carried in args: it must
    # follow the very curve the built-in map follows.
    def rho(alpha, w, a):
        return alpha * brown(w) + (1 - alpha) * (w - a)

    a = jnp.linspace(-0.5, 0.5, 5)
    mine = dh.track(None, a, a, homotopy=dh.CustomHomotopy(rho), solver=HOMPACK)
    builtin = dh.track(brown, a, solver=HOMPACK)
    assert bool(mine.succeeded) and bool(builtin.succeeded)
    assert float(jnp.linalg.norm(brown(mine.value))) <= 1e-10
    np.testing.assert_allclose(np.asarray(mine.value), np.asarray(builtin.value), atol=1e-12)
    assert int(mine.stats["num_steps"]) == int(builtin.stats["num_steps"])
    np.testing.assert_allclose(
        float(mine.stats["arclength"]), float(builtin.stats["arclength"]), rtol=1e-9
    )


@pytest.fixture(scope="module")
def brown_batch():
    anchors = jax.random.uniform(jax.random.PRNGKey(0), (12, 5), minval=-1.0, maxval=1.0)
    return anchors, dh.track_batch(brown, anchors, solver=HOMPACK, width=5, chunk=2)


def test_batch_matches_single_lane_by_lane(brown_batch):
    anchors, batch = brown_batch
    for i in (0, 5, 11):
        single = dh.track(brown, anchors[i], solver=HOMPACK)
        assert bool(single.succeeded) == bool(batch.succeeded[i])
        np.testing.assert_allclose(np.asarray(single.value), np.asarray(batch.value[i]), atol=1e-12)
        assert int(single.stats["num_jac"]) == int(batch.stats["num_jac"][i])
        assert int(single.stats["num_steps"]) == int(batch.stats["num_steps"][i])
        np.testing.assert_allclose(
            float(single.stats["arclength"]), float(batch.stats["arclength"][i]), rtol=1e-12
        )


def test_batch_success_is_verified(brown_batch):
    anchors, batch = brown_batch
    ok = np.asarray(batch.succeeded)
    assert ok.sum() >= 10
    residuals = np.asarray(jax.vmap(lambda w: jnp.linalg.norm(brown(w)))(batch.value))
    assert np.all(residuals[ok] <= 1e-10)
    assert np.all(np.asarray(batch.alpha)[ok] == 1.0)


def test_track_under_jit_and_vmap():
    anchors = jnp.array([[0.0] * 5, [0.2] * 5, [-0.3] * 5])
    run = jax.jit(jax.vmap(lambda a: dh.track(brown, a, solver=HOMPACK).value))
    w = run(anchors)
    for i in range(3):
        assert float(jnp.linalg.norm(brown(w[i]))) <= 1e-10


def test_differentiates_by_implicit_function_theorem():
    # F(w; c) = w^3 + w - c has dw/dc = 1 / (3 w^2 + 1) at its root.
    def f(w, c):
        return w**3 + w - c

    def root(c):
        return dh.track(f, jnp.zeros(1), c).value[0]

    c = jnp.array(3.0)
    w = root(c)
    g = jax.grad(root)(c)
    np.testing.assert_allclose(float(g), 1.0 / (3 * float(w) ** 2 + 1), rtol=1e-10)
    gb = jax.grad(lambda c: dh.track_batch(f, jnp.zeros((2, 1)), c).value.sum())(c)
    np.testing.assert_allclose(float(gb), 2.0 / (3 * float(w) ** 2 + 1), rtol=1e-10)


# Read by `_reads_a_global` at trace time, as the example did.
_C = 0.5


def _reads_a_global(w, args):
    return w**3 - _C


def test_a_changed_global_is_not_answered_from_the_old_program():
    # The cached program baked in c = 0.5; after c = 2.0 it returned 0.5^(1/3) with
    # success=True and residual 1.3e-16, while F(w) = -1.5.
    global _C
    try:
        for c in (0.5, 2.0, 0.5):
            _C = c
            r = dh.track(_reads_a_global, jnp.array([0.1]))
            assert bool(r.succeeded) and r.result == dh.RESULTS.successful
            assert abs(float(_reads_a_global(r.value, None)[0])) <= 1e-10
            np.testing.assert_allclose(float(r.value[0]), c ** (1 / 3), rtol=1e-12)
            assert float(r.residual) == pytest.approx(abs(float(_reads_a_global(r.value, None)[0])))
    finally:
        _C = 0.5


def test_a_changed_closure_is_not_answered_from_the_old_program():
    c = 0.5

    def f(w, args):
        return w**3 - c

    anchors = jnp.array([[0.1], [1.0], [3.0]])
    first = dh.track_batch(f, anchors)
    c = 2.0
    again = dh.track_batch(f, anchors)
    for r, root in ((first, 0.5 ** (1 / 3)), (again, 2 ** (1 / 3))):
        assert r.counts()["successful"] == 3
        np.testing.assert_allclose(np.asarray(r.value)[:, 0], root, rtol=1e-12)


def test_a_map_that_changes_while_it_runs_is_never_verified():
    # A host callback that answers 0.5 to the tracker and 2.0 to the check after it: the
    # compiled program lands on 0.5^(1/3), the fresh evaluation sees F(w) = -1.5.
    calls = {"n": 0, "last": None}

    def host_c():
        calls["n"] += 1
        return np.float64(2.0 if calls["last"] is not None and calls["n"] > calls["last"] else 0.5)

    def f(w, args):
        return w**3 - jax.pure_callback(host_c, jax.ShapeDtypeStruct((), jnp.float64))

    r = dh.track(f, jnp.array([0.1]))
    assert bool(r.succeeded)
    calls["n"] = 0
    dh.track(f, jnp.array([0.1]))
    calls["last"], calls["n"] = calls["n"] - 1, 0  # the check is the run's last call
    r = dh.track(f, jnp.array([0.1]))
    assert r.result == dh.RESULTS.stale_map and not bool(r.succeeded)
    np.testing.assert_allclose(float(r.value[0]), 0.5 ** (1 / 3), rtol=1e-12)
    assert float(r.residual) == pytest.approx(1.5)


@pytest.mark.slow
def test_without_the_fresh_trace_the_same_paths():
    anchors = jax.random.uniform(jax.random.PRNGKey(4), (6, 5), minval=-1, maxval=1)
    fresh = dh.track_batch(brown, anchors)
    cached = dh.track_batch(brown, anchors, fresh=False)
    np.testing.assert_array_equal(np.asarray(fresh.value), np.asarray(cached.value))
    np.testing.assert_array_equal(np.asarray(fresh.succeeded), np.asarray(cached.succeeded))
    np.testing.assert_allclose(np.asarray(fresh.residual), np.asarray(cached.residual), atol=1e-14)


def test_pinned_homotopy_delegates_every_method():
    # The fingerprinted wrapper must pass every method of a homotopy through: a method it
    # did not override would silently fall back to AbstractHomotopy's default.
    from dockhomotopy._homotopy._fresh import Pinned

    methods = {
        name
        for cls in dh.AbstractHomotopy.__mro__
        for name, value in vars(cls).items()
        if callable(value) and not name.startswith("_")
    }
    assert methods and all(name in vars(Pinned) for name in methods), methods


@pytest.mark.slow
def test_no_derivative_through_a_path_that_did_not_succeed():
    # flip's curve from (0, 0) runs off to infinity: the derivative used to be the implicit
    # function theorem's at the last point, 2.1e-4 in the case; it is NaN now.
    def flip_c(w, c):
        return c - w

    g = jax.grad(lambda c: dh.track(flip_c, jnp.zeros(1), c).value[0])(jnp.array(1.0))
    assert np.isnan(float(g))
    assert dh.track(flip_c, jnp.zeros(1), 1.0).result == dh.RESULTS.diverged

    def mixed(w, c):  # lane 0 reaches w = c, lane 1 (w1 > 10) diverges
        return jnp.where(w[0] > 10.0, c - w, w - c)

    anchors = jnp.array([[0.0], [20.0]])
    batch = dh.track_batch(mixed, anchors, 1.0)
    assert list(batch.result_names()) == ["successful", "diverged"]
    g = jax.grad(lambda c: dh.track_batch(mixed, anchors, c).value.sum())(jnp.array(1.0))
    assert np.isnan(float(g))

    def masked(c):
        r = dh.track_batch(mixed, anchors, c)
        return jnp.where(r.succeeded[:, None], r.value, 0.0).sum()

    assert float(jax.grad(masked)(jnp.array(1.0))) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.slow
def test_a_big_batch_is_tracked_in_parts_with_the_same_result(monkeypatch):
    from dockhomotopy._homotopy import _batch

    anchors = jax.random.uniform(jax.random.PRNGKey(3), (150, 5), minval=-1, maxval=1)
    whole = dh.track_batch(brown, anchors)
    sizes = []
    run_tiers = _batch.run_tiers

    def recorded(solver, homotopy, anchors, *args, **kwargs):
        sizes.append(anchors.shape[0])
        return run_tiers(solver, homotopy, anchors, *args, **kwargs)

    monkeypatch.setattr(_batch, "run_tiers", recorded)
    calls = []
    # Parts of at most 76 anchors: a full part and a shorter last one, both padded to 80
    # lanes (one shape, so one program).
    parts = dh.track_batch(brown, anchors, max_lanes=76, progress=lambda *a: calls.append(a))
    assert sizes == [76, 74]  # never more than 76 anchors' states at once
    # Progress counts on over the parts, told between compiled calls, to the whole batch.
    done = [d for d, _ in calls]
    assert done == sorted(done) and {76, 150} <= set(done) and calls[-1] == (150, 150)
    assert list(parts.result_names()) == list(whole.result_names())
    np.testing.assert_array_equal(
        np.asarray(parts.stats["num_jac"]), np.asarray(whole.stats["num_jac"])
    )
    np.testing.assert_allclose(np.asarray(parts.value), np.asarray(whole.value), atol=1e-12)
    np.testing.assert_allclose(np.asarray(parts.residual), np.asarray(whole.residual), atol=1e-14)

    # Two threads on the one device: two shares of 75 anchors (the parts' programs, 80
    # lanes), tracked at the same time, each anchor with the answer of its part above.
    sizes.clear()
    calls.clear()
    threaded = dh.track_batch(brown, anchors, threads=2, progress=lambda *a: calls.append(a))
    assert sizes == [75, 75]
    assert calls[-1] == (150, 150) and all(d <= 150 for d, _ in calls)
    assert list(threaded.result_names()) == list(whole.result_names())
    np.testing.assert_array_equal(
        np.asarray(threaded.stats["num_jac"]), np.asarray(whole.stats["num_jac"])
    )
    np.testing.assert_allclose(np.asarray(threaded.value), np.asarray(whole.value), atol=1e-12)
    with pytest.raises(ValueError, match="over 2 threads needs a linear solver without LAPACK"):
        dh.track_batch(brown, anchors, solver=dh.NormalFlow(linear_solver=dh.LU()), threads=2)

    # The default (no `threads`), as on two cores with shares of 75 anchors at least: the
    # same two threads and answers, each anchor's as on one thread; `DOCKHOMOTOPY_THREADS=1`
    # keeps the batch on one thread.
    monkeypatch.setattr(_batch, "usable_cores", lambda: 2)
    monkeypatch.setattr(_batch, "MIN_SHARE", 75)
    sizes.clear()
    default = dh.track_batch(brown, anchors)
    assert sizes == [75, 75]
    assert list(default.result_names()) == list(threaded.result_names())
    for field in ("value", "residual"):
        np.testing.assert_array_equal(
            np.asarray(getattr(default, field)), np.asarray(getattr(threaded, field))
        )
    np.testing.assert_allclose(np.asarray(default.value), np.asarray(whole.value), atol=1e-12)
    sizes.clear()
    monkeypatch.setenv(_batch.THREADS_ENV, "1")
    dh.track_batch(brown, anchors)
    assert sizes == [150]


def test_the_default_threads_one_per_core_where_nothing_calls_lapack(monkeypatch):
    from dockhomotopy._homotopy._fresh import FreshMap

    def solve_map(w, args):
        return jnp.linalg.solve(jnp.eye(5) + jnp.outer(w, w), w) - 0.5

    plain = FreshMap(dh.FixedPointHomotopy(brown), 5, None)
    lapack = FreshMap(dh.FixedPointHomotopy(solve_map), 5, None)
    assert not plain.uses_lapack() and lapack.uses_lapack()
    flow, cpu = dh.NormalFlow(), tuple(jax.devices()[:1])
    monkeypatch.setattr(_batch, "usable_cores", lambda: 2)
    assert _batch.auto_threads(flow, plain, cpu, 512, 6) == 2
    assert _batch.auto_threads(flow, plain, cpu, 511, 6) == 1  # shares of 256 at least
    assert _batch.auto_threads(flow, lapack, cpu, 4096, 6) == 1
    assert _batch.auto_threads(dh.NormalFlow(linear_solver=dh.LU()), plain, cpu, 4096, 6) == 1
    assert _batch.auto_threads(flow, None, cpu, 4096, 6) == 1  # fresh=False: map unseen
    assert _batch.auto_threads(flow, plain, cpu * 2, 4096, 6) == 1  # one per device
    monkeypatch.setattr(_batch, "usable_cores", lambda: 8)
    assert _batch.auto_threads(flow, plain, cpu, 1024, 6) == 4
    monkeypatch.setattr(_batch, "usable_cores", lambda: 1)
    assert _batch.auto_threads(flow, plain, cpu, 4096, 6) == 1
    for bad in ("many", "0", "-2"):
        monkeypatch.setenv(_batch.THREADS_ENV, bad)
        with pytest.raises(ValueError, match=f"must be an integer >= 1, got '{bad}'") as info:
            dh.track_batch(brown, np.zeros((8, 5)))
        assert "\n" not in str(info.value)


def test_a_batch_whose_results_cannot_fit_is_refused_before_any_work():
    # 10^12 anchors: a broadcast view (no memory), refused before it is copied.
    anchors = np.broadcast_to(np.zeros(5), (10**12, 5))
    with pytest.raises(ValueError, match=r"needs about .* GB for its results alone") as info:
        dh.track_batch(brown, anchors)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="`max_lanes` must be an integer"):
        dh.track_batch(brown, jnp.zeros((2, 5)), max_lanes=0)


class TestValidation:
    def test_anchor_rank_and_shape(self):
        with pytest.raises(ValueError, match="shape"):
            dh.track(brown, jnp.zeros((2, 5)))
        with pytest.raises(ValueError, match="shape"):
            dh.track_batch(brown, jnp.zeros(5))

    def test_nonfinite_anchor(self):
        with pytest.raises(ValueError, match="non-finite"):
            dh.track(brown, jnp.array([0.0, jnp.nan, 0, 0, 0]))
        with pytest.raises(ValueError, match=r"non-finite.*\(1, 2\)"):
            dh.track_batch(brown, jnp.zeros((3, 5)).at[1, 2].set(jnp.inf))

    def test_wrong_output_shape_and_dtype(self):
        with pytest.raises(ValueError, match="shape"):
            dh.track(lambda w, args: w[:2], jnp.zeros(3))
        with pytest.raises(TypeError, match="float64"):
            dh.track(lambda w, args: w.astype(jnp.float32), jnp.zeros(3))

    def test_checked_maps_are_remembered_by_args_shapes(self):
        # A map that passed is not traced again for the same args shapes, but new shapes in
        # args are checked afresh (here they make the output the wrong size).
        def f(w, args):
            return w * args["s"]

        from dockhomotopy._homotopy import _track

        ok = {"s": jnp.ones(3)}
        dh.track_batch(f, jnp.zeros((2, 3)), ok)
        assert any(getattr(key[0], "fn", None) is f for key in _track._CHECKED)
        with pytest.raises(ValueError, match="shape"):
            dh.track_batch(f, jnp.zeros((2, 3)), {"s": jnp.ones((2, 3))})
        with pytest.raises(ValueError, match="shape"):  # a failed check is not remembered
            dh.track_batch(f, jnp.zeros((2, 3)), {"s": jnp.ones((2, 3))})

    def test_float32_anchor_is_promoted(self):
        r = dh.track(brown, np.zeros(5, np.float32), solver=HOMPACK)
        assert r.value.dtype == jnp.float64 and bool(r.succeeded)

    @pytest.mark.parametrize(
        "kwargs",
        [
            dict(rtol=-1.0),
            dict(hmin=1.0, hmax=0.5),
            dict(bmax=0.5),
            dict(max_steps=0),
            dict(linear_solver="svd"),
            dict(max_turn=4.0),
            dict(record=-1),
            dict(corrector_test="residual"),
        ],
    )
    def test_nonsensical_options(self, kwargs):
        with pytest.raises(ValueError):
            dh.NormalFlow(**kwargs)

    @pytest.mark.parametrize(
        "kwargs, message",
        [
            # 2**31 used to wrap the int32 step counter's limit: every path ended at step 0.
            (dict(max_steps=2**31), r"`max_steps` must be an integer in \[1, 2147483647\]"),
            (dict(max_steps=2**32 + 1000), r"in \[1, 2147483647\]"),
            (dict(max_steps=10**30), r"in \[1, 2147483647\]"),
            (dict(max_steps=True), "got True"),
            (dict(max_steps=10.0), "got 10.0"),
            (dict(endgame_iters=np.bool_(True)), "`endgame_iters` must be an integer"),
            (dict(restarts=2**31), "`restarts`"),
            (dict(endgame_chords=-1), r"`endgame_chords` must be an integer in \[0,"),
            (dict(max_corrector_iters=0), "`max_corrector_iters`"),
            (dict(record=10**9), "GB of curve per path"),
            (dict(record=10**6 + 1), r"at most 1000000"),
            (dict(rank_tol=-1.0), "`rank_tol` must be a finite number > 0"),
            (dict(rank_tol=float("nan")), "`rank_tol` must be a finite number > 0"),
            (dict(rank_tol=1.0), r"\(0, 1\)"),
            (dict(rtol=True), "`rtol` must be a finite number"),
        ],
    )
    def test_integer_and_rank_options(self, kwargs, message):
        with pytest.raises(ValueError, match=message) as info:
            dh.NormalFlow(**kwargs)
        assert "\n" not in str(info.value)

    def test_numpy_scalars_are_accepted_as_options(self):
        opts = dh.NormalFlow(
            max_steps=np.int64(3),
            record=np.int32(4),
            max_turn=np.float64(1.0),
            rtol=np.float32(1e-4),
        )
        assert type(opts.max_steps) is int and type(opts.max_turn) is float
        on_solver = dh.track(brown, jnp.zeros(5), solver=opts)
        # The budget and the record as per-call settings instead: the same run.
        per_call = dh.track(
            brown,
            jnp.zeros(5),
            solver=dh.NormalFlow(max_turn=np.float64(1.0), rtol=np.float32(1e-4)),
            options=dict(max_steps=np.int64(3), record=np.int32(4)),
        )
        for r in (on_solver, per_call):
            assert r.result == dh.RESULTS.max_steps_reached
            assert int(r.stats["num_steps"]) + int(r.stats["num_rejected"]) == 3
            assert int(r.curve.count) == 4  # the start and three accepted points
        np.testing.assert_array_equal(np.asarray(per_call.curve.y), np.asarray(on_solver.curve.y))
        with pytest.raises(ValueError, match="`max_steps` must be an integer"):
            dh.track(brown, jnp.zeros(5), options=dict(max_steps=0))

    @pytest.mark.parametrize(
        "kwargs, message",
        [
            (dict(width=True), "`width` must be an integer"),
            (dict(width=0), r"\[1, 2147483647\], got 0"),
            (dict(width=2.0), "got 2.0"),
            (dict(chunk=False), "`chunk` must be an integer"),
            (dict(width=2**31), "`width`"),
            (dict(devices=[]), "`devices` must name at least one device"),
            (dict(threads=0), r"`threads` must be an integer in \[1, 2147483647\], got 0"),
        ],
    )
    def test_pool_sizes(self, kwargs, message):
        with pytest.raises(ValueError, match=message):
            dh.track_batch(brown, jnp.zeros((2, 5)), **kwargs)

    def test_empty_batch(self):
        with pytest.raises(ValueError, match=r"empty: N must be >= 1, got shape \(0, 5\)"):
            dh.track_batch(brown, jnp.zeros((0, 5)))

    def test_options_type(self):
        with pytest.raises(TypeError):
            dh.track(brown, jnp.zeros(5), options=3)
        with pytest.raises(TypeError, match="AbstractTracker"):
            dh.track(brown, jnp.zeros(5), solver=dict(rtol=5e-5))
        with pytest.raises(ValueError, match="per-call settings"):
            dh.track(brown, jnp.zeros(5), solver=HOMPACK, options=dict(rtol=5e-5))


def test_stragglers_move_to_narrower_pools():
    # 40 anchors in a pool of 16, then of 8 (the narrowest pool allowed here, 8 instead of
    # 16, to keep the test small): lanes whose curves diverge (w1 > 10) take longer than
    # the rest; every lane must still match its single-anchor run.
    def mixed(w, args):
        return jnp.where(w[1] > 10.0, 1.0 - w, brown(w, None)[:2])

    key = jax.random.PRNGKey(2)
    anchors = jax.random.uniform(key, (40, 2), minval=-1, maxval=1)
    anchors = anchors.at[::7, 1].set(20.0)
    widths = []
    advance = _batch._advance_tier
    spy = lambda *a, **k: widths.append(a[7]) or advance(*a, **k)  # noqa: E731
    with (
        unittest.mock.patch.object(_batch, "_advance_tier", spy),
        unittest.mock.patch.object(_batch, "_NARROWEST", 8),
    ):
        batch = dh.track_batch(mixed, anchors, width=16, chunk=2)
    assert sorted(set(widths)) == [8, 16]  # the stragglers moved to the narrower pool
    traced = jax.jit(lambda a: dh.track_batch(mixed, a, width=16, chunk=2))(anchors)
    np.testing.assert_array_equal(
        np.asarray(batch.stats["num_jac"]), np.asarray(traced.stats["num_jac"])
    )
    assert list(batch.result_names()[::7]) == ["diverged"] * 6
    # Diverged lanes end far out (||w|| ~ 1e4), where rounding differs between vmapped and
    # single runs; compare the finished paths exactly.
    for i in (1, 13, 39):
        single = dh.track(mixed, anchors[i])
        assert bool(single.succeeded) == bool(batch.succeeded[i])
        np.testing.assert_allclose(np.asarray(single.value), np.asarray(batch.value[i]), atol=1e-12)
        assert int(single.stats["num_jac"]) == int(batch.stats["num_jac"][i])
