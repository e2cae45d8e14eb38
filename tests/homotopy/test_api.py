"""The tracker's interface: solver and per-call options, the solution object, `throw`, the
linear solvers as objects, the result codes against optimistix's, and the old spellings."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy import _deprecated
from tests.helpers import brown

HOMPACK = dh.NormalFlow(rtol=5e-5, atol=5e-5)


@pytest.fixture
def fresh_warnings(monkeypatch):
    # Each deprecation warns once per process: forget the ones given so far.
    monkeypatch.setattr(_deprecated, "WARNED", set())


@pytest.fixture(scope="module")
def reference():
    return dh.track(brown, jnp.zeros(5), solver=HOMPACK)


def test_normal_flow_is_a_tracker_and_its_solution_is_shaped_like_optimistix(reference):
    assert isinstance(HOMPACK, dh.AbstractTracker)
    r = reference
    assert r.result == dh.RESULTS.successful and bool(r.succeeded)
    np.testing.assert_allclose(np.asarray(r.value), np.ones(5), atol=1e-10)
    assert float(r.alpha) == 1.0
    assert set(r.stats) == {"num_steps", "num_rejected", "num_jac", "arclength", "restarts"}
    assert int(r.stats["num_jac"]) > int(r.stats["num_steps"]) > 0
    # The final state: the last accepted point overshot alpha = 1, the one before did not.
    assert isinstance(r.state, dh.NormalFlowState) and r.state.record is None
    assert float(r.state.previous.y[0]) < 1.0 <= float(r.state.current.y[0])
    np.testing.assert_allclose(
        float(r.state.previous.s) + float(jnp.linalg.norm(r.state.current.y - r.state.previous.y)),
        float(r.state.current.s),
        rtol=1e-14,
    )
    sol = r.to_optimistix()
    assert isinstance(sol, optx.Solution) and sol.result == optx.RESULTS.successful
    np.testing.assert_array_equal(np.asarray(sol.value), np.asarray(r.value))


def test_old_spellings_warn_once_and_give_the_same_answer(reference, fresh_warnings):
    with pytest.warns(DeprecationWarning, match=r"pass `solver=NormalFlow\(...\)`"):
        old = dh.track(brown, jnp.zeros(5), options=HOMPACK)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once: the second use is silent
        again = dh.track(brown, jnp.zeros(5), options=dict(rtol=5e-5, atol=5e-5))
    for r in (old, again):
        np.testing.assert_array_equal(np.asarray(r.value), np.asarray(reference.value))
        assert int(r.stats["num_jac"]) == int(reference.stats["num_jac"])
    renamed = {
        "w": reference.value,
        "lam": reference.alpha,
        "success": reference.succeeded,
        "num_jac": reference.stats["num_jac"],
        "num_steps": reference.stats["num_steps"],
        "num_rejected": reference.stats["num_rejected"],
        "arclength": reference.stats["arclength"],
        "restarts": reference.stats["restarts"],
    }
    for name, new in renamed.items():
        with pytest.warns(DeprecationWarning, match=f"TrackResult.{name}` is deprecated"):
            np.testing.assert_array_equal(np.asarray(getattr(reference, name)), np.asarray(new))
    with pytest.raises(ValueError, match="pass the tracker once"):
        dh.track(brown, jnp.zeros(5), solver=HOMPACK, options=HOMPACK)


def test_throw_on_a_path_that_succeeds_returns_it(reference):
    r = dh.track(brown, jnp.zeros(5), solver=HOMPACK, throw=True)
    np.testing.assert_array_equal(np.asarray(r.value), np.asarray(reference.value))


def test_linear_solvers_are_objects_and_the_old_strings_map_to_them(fresh_warnings):
    with pytest.warns(DeprecationWarning, match=r"linear_solver=dh.LU\(\)"):
        old = dh.NormalFlow(linear_solver="lu")
    assert old.linear_solver == dh.LU()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert dh.NormalFlow(linear_solver="gauss").linear_solver == dh.GaussJordan()
    assert dh.AutoLinearSolver().resolve(24) == dh.GaussJordan()
    assert dh.AutoLinearSolver().resolve(25) == dh.LU()
    assert dh.AutoLinearSolver(gauss_max_size=3).resolve(4) == dh.LU()
    assert not dh.GaussJordan().uses_lapack(9) and dh.QR().uses_lapack(9)
    with pytest.raises(ValueError, match="must be an AbstractLinearSolver"):
        dh.NormalFlow(linear_solver="svd")
    jac = jax.random.normal(jax.random.PRNGKey(0), (4, 4))
    r = jax.random.normal(jax.random.PRNGKey(1), (4,))
    for solver in (dh.GaussJordan(), dh.LU(), dh.QR()):
        step, _ = solver.newton_step(jac, r)
        np.testing.assert_allclose(np.asarray(jac @ step), np.asarray(r), atol=1e-12)


def test_result_codes_convert_to_and_from_optimistix():
    assert dh.RESULTS[dh.RESULTS.lost].startswith("The curve came back")
    for name, other in dh._homotopy._results.TO_OPTIMISTIX.items():
        assert dh.to_optimistix(getattr(dh.RESULTS, name)) == getattr(optx.RESULTS, other)
    for name, other in dh._homotopy._results.FROM_OPTIMISTIX.items():
        assert dh.from_optimistix(getattr(optx.RESULTS, name)) == getattr(dh.RESULTS, other)
    # Both ways, for every code, with a batch's shape.
    codes = [getattr(dh.RESULTS, n) for n in dh._homotopy._results.NAMES]
    batch = jax.vmap(lambda i: dh.RESULTS.where(i == 0, codes[3], codes[6]))(jnp.arange(3))
    assert list(dh.to_optimistix(batch) == optx.RESULTS.singular) == [True, False, False]
    round_trip = dh.from_optimistix(dh.to_optimistix(batch))
    assert np.array_equal(np.asarray(round_trip == batch), [True, True, True])
    kept = ("successful", "max_steps_reached", "singular_jacobian", "nonfinite", "diverged")
    for name in dh._homotopy._results.NAMES:
        code = getattr(dh.RESULTS, name)
        same = bool(dh.from_optimistix(dh.to_optimistix(code)) == code)
        assert same == (name in kept), name
    counts = dh.count_results(batch)
    assert (
        counts["singular_jacobian"] == 1 and counts["diverged"] == 2 and sum(counts.values()) == 3
    )
