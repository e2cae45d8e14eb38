"""The benchmarks' NumPy residuals agree with the package's JAX residuals, and every benchmark
script runs end to end in --quick mode and writes its JSON."""

import json
import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from benchmarks import _numpy_residual as nr
from benchmarks import bench_scaling

# scipy is in the `test` extra: without it these tests fail rather than skip.
ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _random_points(problem, num, seed):
    lo, hi = problem.default_anchor_box()
    # Wider than the anchor box, t_f of both signs away from 0: the residuals must agree
    # wherever a solver may wander, not only at the anchors.
    rng = np.random.default_rng(seed)
    w = rng.uniform(3 * lo - 1, 3 * hi + 1, size=(num, problem.num_unknowns))
    w[:, -1] = rng.choice([-1.0, 1.0], num) * rng.uniform(0.2, 4.0, num)
    return w


CLOSED_FORM = {
    "example1": (lambda: dh.example1(beta_deg=45.0), nr.problem1_residual, {}),
    "example1_beta_-135": (lambda: dh.example1(beta_deg=-135.0), nr.problem1_residual, {}),
    "example3": (dh.example3, nr.problem2_residual, {}),
    "example2": (
        dh.example2,
        nr.problem2_residual,
        {"match": (0, 1, 2), "match_velocity": (0, 1)},
    ),
    "six_links": (lambda: bench_scaling.link_problem(6), nr.problem1_residual, {}),
}


@eqx.filter_jit
def _jax_residuals(problem, ws, args):
    return jax.vmap(problem.residual, in_axes=(0, None))(ws, args)


@pytest.mark.parametrize("name", sorted(CLOSED_FORM))
def test_numpy_residual_matches_jax(name):
    make, residual, kwargs = CLOSED_FORM[name]
    problem, args = make()
    a = nr.numpy_args(args)
    ws = _random_points(problem, 20, seed=len(name))
    expected_all = np.asarray(_jax_residuals(problem, jnp.asarray(ws), args))
    for w, expected in zip(ws, expected_all):
        got = residual(w, a, **kwargs)
        assert got.shape == expected.shape
        np.testing.assert_allclose(
            got, expected, rtol=1e-12, atol=1e-12 * (1 + np.abs(expected).max())
        )


def test_weighted_numpy_residual_matches_jax():
    # Two different integrators (diffrax Tsit5 at rtol 1e-10, scipy DOP853 at 1e-12): they
    # agree to the integration error, not to rounding.
    problem, args = dh.weighted_example(kind=1)
    a = nr.numpy_args(args)
    lo, hi = problem.default_anchor_box()
    ws = np.random.default_rng(3).uniform(lo, hi, size=(5, problem.num_unknowns))
    expected_all = np.asarray(_jax_residuals(problem, jnp.asarray(ws), args))
    for w, expected in zip(ws, expected_all):
        got = nr.weighted_problem1_residual(w, a)
        np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8)
        assert np.max(np.abs(got - expected)) > 0.0  # the integration is not a closed form


def test_weighted_extremal_is_curved_and_conserves_energy():
    # Along an extremal of φ = q̇ᵀM(q)q̇ the "energy" q̇ᵀMq̇ is constant (φ has no explicit t),
    # and the angles do not move at constant speed.
    a = nr.numpy_args(dh.weighted_example(kind=1)[1])
    qdot0 = np.array([0.3, -0.2, 0.9, -0.7, 0.5])
    q_f, qdot_f, cost = nr.weighted_flow(qdot0, 2.0, a["C0"])
    e0 = qdot0 @ (nr.weighted_mass(a["C0"]) * qdot0)
    e1 = qdot_f @ (nr.weighted_mass(q_f) * qdot_f)
    np.testing.assert_allclose(e1, e0, rtol=1e-10)
    np.testing.assert_allclose(cost, 2.0 * e0, rtol=1e-10)
    assert np.max(np.abs(qdot_f[2:] - qdot0[2:])) > 1e-2


def _run(script, tmp_path, *extra):
    done = subprocess.run(
        [sys.executable, str(BENCH / script), "--quick", "--results-dir", str(tmp_path), *extra],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


# The quick runs of bench_compare and bench_scaling compile two of the same programs (Example
# 1 from 8 anchors): one after the other, on one xdist worker, the second loads them from
# JAX's cache instead of compiling them at the same time as the first.
EXAMPLE1_QUICK = pytest.mark.xdist_group("bench-example1-quick")


@pytest.mark.slow
@EXAMPLE1_QUICK
def test_bench_compare_quick(tmp_path):
    # Example 1 only: each further problem is a tracker to compile in two processes (about
    # a minute of the suite); its rows are made by the same functions as Example 1's.
    out = _run("bench_compare.py", tmp_path, "--only", "example1")
    payload = json.loads((tmp_path / "compare_quick.json").read_text())
    assert set(payload["sections"]) == {"example1"}
    methods = {r["method"] for r in payload["sections"]["example1"]}
    assert {
        "dockhomotopy",
        "scipy-hybr",
        "scipy-lm",
        "optimistix-newton",
        "optimistix-lm",
    } <= methods
    try:
        import casadi  # noqa: F401

        assert "casadi-ipopt" in methods
    except ImportError:
        assert any("casadi" in n for n in payload["notes"])
    for rows in payload["sections"].values():
        for row in rows:
            assert 0.0 <= row["verified"] <= 1.0 and 0.0 <= row["at_best"] <= row["verified"]
            assert row["run_s"] > 0 and row["compile_s"] >= 0
    if (os.cpu_count() or 1) > 1:  # one host device and one scipy process per core
        assert any(m.startswith("dockhomotopy-cores") for m in methods)
        assert any(m.startswith("scipy-hybr-cores") for m in methods)
        assert payload["ratios"]["example1"]["all_cores_over_scipy_hybr_all_cores"] is not None
    if hasattr(os, "sched_setaffinity"):  # the one-core methods ran pinned, in a child
        assert payload["one_core_pinned"] is True
        # --quick leaves out the unpinned row (the pinned row's call, compiled again).
        assert "dockhomotopy-1-device-unpinned" not in methods
        assert any("1-device-unpinned left out" in n for n in payload["notes"])
    dock = {r["method"]: r for r in payload["sections"]["example1"]}["dockhomotopy"]
    assert dock["verified"] > 0.5
    assert "| method |" in out
    assert payload["ratios"]["example1"]["dockhomotopy_over_scipy_hybr"] is not None


@pytest.mark.slow
@EXAMPLE1_QUICK
def test_bench_scaling_quick(tmp_path):
    _run("bench_scaling.py", tmp_path)
    payload = json.loads((tmp_path / "scaling_quick.json").read_text())
    assert [r["anchors"] for r in payload["batch"]["rows"]] == [1, 8]
    assert [r["links"] for r in payload["links"]["rows"]] == [3, 4]
    assert payload["links"]["growth_exponents"]["per_path_vs_unknowns"] is not None


@pytest.mark.slow
def test_bench_compile_quick(tmp_path):
    _run("bench_compile.py", tmp_path)
    payload = json.loads((tmp_path / "compile_quick.json").read_text())
    first, second = payload["rows"]
    assert first["cache_files"] > 0
    # The second process reads the cache instead of compiling: its first call is cheaper.
    assert second["first_call_s"] < first["first_call_s"]


@pytest.mark.slow
def test_bench_reference_quick(tmp_path):
    # Non-homotopy multistarts (SLSQP on the straight-line NLP, optimistix on the residual);
    # every stored root is re-verified on the package's residual. Example 3 only: Example 2
    # runs the same functions on another problem (about a minute of the suite more).
    _run("bench_reference.py", tmp_path, "--only", "example3")
    payload = json.loads((tmp_path / "reference_problem2_quick.json").read_text())
    assert payload["metadata"]["quick"] is True
    assert payload["metadata"]["examples"] == ["example3"] and "example2" not in payload
    roots = payload["example3"]["roots"]
    assert roots
    for root in roots:
        assert root["residual"] <= 1e-10 and root["t_f"] > 0
        assert root["starts_found"] == sum(root["found_by"].values()) >= 1
    costs = [r["cost"] for r in roots]
    assert costs == sorted(costs)
    assert payload["example3"]["cheapest"] == roots[0]
    problem, args = dh.example3()
    w = jnp.asarray(roots[0]["w"])
    residual, cost = eqx.filter_jit(lambda w: (problem.residual(w, args), problem.cost(w, args)))(w)
    fresh = float(jnp.linalg.norm(residual))
    assert np.isfinite(fresh) and fresh <= 1e-10
    assert float(cost) == pytest.approx(roots[0]["cost"], rel=1e-10)


def test_bench_reference_rejects_an_unknown_example(capsys):
    from benchmarks import bench_reference

    with pytest.raises(SystemExit) as exit_:
        bench_reference.main(["--quick", "--only", "example9"])
    assert exit_.value.code == 2
    assert "unknown example ['example9']" in capsys.readouterr().err


def test_bench_reliability_tracks_a_section_in_parts_and_keeps_only_counts(monkeypatch):
    # The memory bound of issue 13: a section of any count is run `part` paths at a time,
    # part i from fold_in(PRNGKey(SEED), i), and only each part's counts survive it.
    from benchmarks import bench_reliability

    calls = []

    def fake_part(name, count, key):
        calls.append((name, count, np.asarray(key).tolist()))
        names = np.array(["successful"] * (count - 1) + ["lost"])
        residuals = np.full(count - 1, 1e-14)
        residuals[0] = 1.0  # one false success per part
        return names, residuals, "box", "fixed-point"

    monkeypatch.setattr(bench_reliability, "_part", fake_part)
    row = bench_reliability.run_section("jump", count=20, part=8)
    key = jax.random.PRNGKey(bench_reliability.SEED)
    assert calls == [
        ("jump", n, np.asarray(jax.random.fold_in(key, i)).tolist())
        for i, n in enumerate((8, 8, 4))
    ]
    assert row["codes"] == {"lost": 3, "successful": 17} and row["paths"] == 20
    assert row["false_successes"] == 3 and row["max_numpy_residual"] == 1.0
    # Nothing per path is kept: every value of the row is a number, a string or a dict of
    # counts.
    assert all(isinstance(v, (int, float, str, dict)) for v in row.values())


def test_bench_weighted_counts_integration_steps_per_recorded_point():
    # `--steps`: the mean adaptive step count of the tracked map's flow over each path's
    # recorded points (the columns after alpha), the points past `count` left out.
    from types import SimpleNamespace

    from benchmarks import bench_weighted

    problem, args = dh.weighted_example(kind=1)
    short = np.r_[0.5, 0.5 * np.ones(problem.num_unknowns - 2), 0.2, 0.5]  # alpha, w
    far = short.copy()
    far[1 : 1 + problem.num_coordinates] = 15.0
    far[-1] = 3.0  # t_f: an extremal that travels much farther
    far[-2] = 1e-3  # a multiplier, which would be t_f if alpha were read as an unknown
    junk = np.full_like(short, np.nan)  # past `count`: must not be integrated
    curve = SimpleNamespace(
        y=np.stack([[short, short, junk], [far, junk, junk]]), count=np.array([2, 1])
    )
    steps = bench_weighted._integration_steps(
        jax, np, problem, args, SimpleNamespace(track=SimpleNamespace(curve=curve))
    )
    assert steps.shape == (2,) and np.all(np.isfinite(steps))
    assert steps[0] >= 1 and steps[0] == np.round(steps[0])  # one point, twice
    assert steps[1] > 3 * steps[0]
