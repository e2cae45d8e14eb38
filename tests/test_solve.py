"""`solve`, `sweep`, verification of every reported solution, sharding over devices, and
derivatives of solutions by the implicit function theorem."""

import json
import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy._implicit import forward_differentiable
from tests.helpers import brown, validate_output


class BrownProblem(dh.AbstractProblem):
    """A stand-in problem: Brown's function shifted by args["c"]; its configuration is w, its
    final time w[-1] (admissible when positive), its cost |w|^2."""

    @property
    def num_unknowns(self):
        return 5

    def residual(self, w, args):
        return brown(w) - args["c"]

    def cost(self, w, args):
        return jnp.sum(w**2)

    def final_time(self, w, args):
        return w[-1]

    def admissible(self, w, args):
        return w[-1] > 0


class LegacyBrownProblem(eqx.Module):
    """The same problem in the duck-typed interface of earlier releases (`endpoint`)."""

    num_unknowns: int = 5

    def residual(self, w, args):
        return brown(w) - args["c"]

    def default_anchor_box(self):
        return -np.ones(self.num_unknowns), np.ones(self.num_unknowns)

    def endpoint(self, w, args):
        return dh.Endpoint(q_f=w, qdot_f=w, t_f=w[-1], cost=jnp.sum(w**2), ok=jnp.array(True))


class PolarPoint(dh.AbstractProblem):
    """Not a docking problem: the polar coordinates (r, theta) of the point (1, 1), for a
    joint that may turn at most one and a half turns either way. Its roots are r = sqrt(2),
    theta = pi/4 + 2 pi k (admissible for |theta| <= 3 pi) and r = -sqrt(2), theta = 5 pi/4
    + 2 pi k (not); theta is an angle, and there is no cost, time or second-order test."""

    @property
    def num_unknowns(self):
        return 2

    @property
    def unknown_names(self):
        return ["r", "theta"]

    def residual(self, w, args):
        r, theta = w
        return jnp.stack([r * jnp.cos(theta), r * jnp.sin(theta)]) - args

    @property
    def angles(self):
        return (False, True)

    def admissible(self, w, args):
        return (w[0] > 0) & (jnp.abs(w[1]) <= 3 * jnp.pi)


def brown_args(c=0.0):
    return {"c": jnp.asarray(c, jnp.float64)}


@pytest.fixture(scope="module")
def example1_report():
    problem, args = dh.example1(45.0)
    return problem, args, dh.solve(problem, args, num_anchors=16, key=jax.random.PRNGKey(7))


def test_example1_solutions_are_verified(example1_report):
    problem, args, report = example1_report
    assert report.anchors == 16
    assert sum(report.results.values()) == 16
    assert report.reached >= 15
    assert report.solutions, "no solution found"
    ws = jnp.asarray(np.stack([s.w for s in report.solutions]))
    fresh = jax.jit(jax.vmap(problem.residual, in_axes=(0, None)))(ws, args)
    assert np.all(np.linalg.norm(np.asarray(fresh), axis=1) <= 1e-10)
    for s in report.solutions:
        assert s.residual <= 1e-10 and s.t_f > 0
    assert sum(s.count for s in report.solutions) == report.reached
    costs = [s.cost for s in report.solutions]
    assert costs == sorted(costs)
    best = report.best
    assert abs(best.t_f - 0.977) < 5e-3
    assert best.kind == "minimum"
    # The cost of a straight-line extremal is |q_dot(0)|^2 t_f.
    qdot0 = best.w[: problem.num_coordinates]
    np.testing.assert_allclose(best.cost, np.dot(qdot0, qdot0) * best.t_f, rtol=1e-10)


def test_report_serialises(example1_report):
    _, _, report = example1_report
    d = report.to_dict()
    assert set(d) >= {"anchors", "reached", "results", "solutions"}
    validate_output(json.loads(report.to_json()), "report")
    assert set(d["solutions"][0]) >= {"t_f", "cost", "q_f", "w", "count", "residual", "kind"}
    assert d["meta"]["command"] is None and d["meta"]["anchor_box"]["units"] == "unknowns"
    assert "t_f [s]" in report.summary()


def test_deterministic_for_a_key():
    p = BrownProblem()
    a = dh.solve(p, brown_args(), num_anchors=8, key=jax.random.PRNGKey(3), classify=False)
    # Progress is told from Python between the tracker's compiled calls: no result changes.
    calls = []
    b = dh.solve(
        p,
        brown_args(),
        num_anchors=8,
        key=jax.random.PRNGKey(3),
        classify=False,
        progress=lambda *told: calls.append(told),
    )
    for x, y in zip(jax.tree.leaves(a.track), jax.tree.leaves(b.track)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert calls and calls[-1] == (8, 8) and {total for _, total in calls} == {8}
    assert [done for done, _ in calls] == sorted(done for done, _ in calls)
    with pytest.raises(ValueError, match="progress must be True, False or a function"):
        dh.solve(p, brown_args(), num_anchors=8, progress="yes")
    c = dh.solve(p, brown_args(), num_anchors=8, key=jax.random.PRNGKey(4), classify=False)
    assert not np.array_equal(np.asarray(a.track.value), np.asarray(c.track.value))
    # Both draws in one call on two threads: each is one thread's share, and its answers
    # are those of its own call, bitwise.
    both = np.concatenate(
        [dh.solve_anchors(p, brown_args(), 8, jax.random.PRNGKey(k)) for k in (3, 4)]
    )
    d = dh.solve(p, brown_args(), anchors=both, classify=False, threads=2)
    for x, y, z in zip(
        jax.tree.leaves(d.track), jax.tree.leaves(a.track), jax.tree.leaves(c.track)
    ):
        np.testing.assert_array_equal(np.asarray(x), np.concatenate([y, z]))
    with pytest.raises(ValueError, match="`threads` is for a local run"):
        dh.solve(p, brown_args(), num_anchors=8, threads=2, executor=dh.ProcessPool(2))


def test_failed_verification_is_a_failure():
    # With an impossible residual tolerance no tracker success survives re-verification.
    p = BrownProblem()
    # (A landing that hits a root exactly, ||F|| = 0, passes any tolerance, and only such
    # landings may count as reached. With c = 0 the root is (1, ..., 1), and how many land
    # on it exactly changed with XLA's optimisation level (1 of 8 at level 3, 3 at level 0);
    # the root for c = 0.1 is not a machine number, and none did at either level.)
    report = dh.solve(p, brown_args(0.1), num_anchors=8, residual_tol=1e-300, classify=False)
    assert all(s.residual == 0.0 for s in report.solutions)
    successes = int(np.sum(np.asarray(report.track.succeeded)))
    assert report.results["unverified"] + report.reached == successes
    assert report.results["unverified"] >= 6
    assert sum(report.results.values()) == 8


class ApproximatedBrown(BrownProblem):
    """Brown's problem tracked on an approximation of itself (`for_tracking`): F + error."""

    error: float = 0.0
    cheap_error: float = 1e-6

    def residual(self, w, args):
        return brown(w) - args["c"] + self.error * jnp.cos(w)

    def for_tracking(self):
        return ApproximatedBrown(self.cheap_error, self.cheap_error) if self.error == 0 else self


def test_answers_of_the_tracked_approximation_are_polished_on_the_problem():
    problem, args = ApproximatedBrown(), brown_args(0.1)
    cheap = problem.for_tracking()
    report = dh.solve(problem, args, num_anchors=8, classify=False)
    direct = dh.solve(cheap, args, num_anchors=8, classify=False)
    assert direct.reached >= 4 and report.reached == direct.reached
    for s in report.solutions:
        # Roots of the problem itself (the approximation's residual there is ~1e-6).
        assert float(jnp.linalg.norm(problem.residual(jnp.asarray(s.w), args))) <= 1e-12
        assert float(jnp.linalg.norm(cheap.residual(jnp.asarray(s.w), args))) > 1e-8
    # The polish took Newton steps on the reached paths, and only on those.
    extra = np.asarray(report.track.stats["num_jac"]) - np.asarray(direct.track.stats["num_jac"])
    reached = np.asarray(report.track.succeeded)
    assert np.all((extra[reached] >= 1) & (extra[reached] <= 6)) and np.all(extra[~reached] == 0)


class SquarePlusOne(dh.AbstractProblem):
    """w² + 1 = 0 (no real root), tracked on w² − 1 = 0: no polish can succeed."""

    sign: float = 1.0

    @property
    def num_unknowns(self):
        return 1

    def residual(self, w, args):
        return w**2 + self.sign

    def for_tracking(self):
        return SquarePlusOne(-1.0)


def test_a_polish_that_fails_is_unverified_never_a_solution():
    report = dh.solve(SquarePlusOne(), None, anchors=np.array([[0.5], [2.0], [-3.0]]))
    successes = int(np.sum(np.asarray(report.track.succeeded)))  # the approximation's ±1
    assert successes >= 2
    assert report.reached == 0 and report.solutions == []
    assert report.results["unverified"] == successes


def test_deduplicates_and_relates():
    p = BrownProblem()
    report = dh.solve(p, brown_args(), num_anchors=32, classify=False)
    ws = np.stack([s.w for s in report.solutions])
    for i in range(len(ws)):
        for j in range(i):
            assert np.linalg.norm(ws[i] - ws[j]) > 1e-6
    np.testing.assert_allclose(report.best.w, np.ones(5), atol=1e-10)


def test_solve_a_problem_that_is_not_docking():
    # Anchors beside three roots a whole turn apart in theta, the last beyond the joint limit.
    anchors = np.array([[1.3, 0.7], [1.5, 0.8 + 2 * np.pi], [1.4, 0.8 + 4 * np.pi]])
    report = dh.solve(PolarPoint(), jnp.ones(2), anchors=anchors)
    assert sum(report.results.values()) == 3
    assert report.reached == 2 and report.results["nonphysical"] == 1
    a, b = sorted(report.solutions, key=lambda s: s.w[1])
    for s in (a, b):
        assert s.residual <= 1e-10 and s.kind == "unchecked" and s.count == 1
        np.testing.assert_allclose(s.w[0], np.sqrt(2), rtol=1e-10)
    np.testing.assert_allclose([a.w[1], b.w[1]], [np.pi / 4, np.pi / 4 + 2 * np.pi], rtol=1e-10)
    (index_b,) = [i for i, s in enumerate(report.solutions) if s is b]
    assert a.related == [(index_b, "winding")]
    payload = json.loads(report.to_json())
    assert [s["t_f"] for s in payload["solutions"]] == [None, None]
    # A problem that states no units, with explicit anchors: no box, the unknowns' names.
    validate_output(payload, "report")
    meta = payload["meta"]
    assert meta["anchor_box"] is None and meta["units"] == {}
    assert meta["coordinate_names"] == meta["unknown_names"] == ["r", "theta"]


def test_a_problem_of_the_earlier_interface_warns_and_means_the_same():
    # `solve` sees a problem only through `as_problem`: the wrapped duck-typed problem must
    # answer every question as its AbstractProblem twin does.
    from dockhomotopy._problem import as_problem
    from dockhomotopy._solve import _verify

    with pytest.warns(DeprecationWarning, match="AbstractProblem"):
        old = as_problem(LegacyBrownProblem())
    new = as_problem(BrownProblem())
    assert new is as_problem(new)
    ws = jnp.asarray(np.random.default_rng(0).uniform(-2, 2, (6, 5)))
    for a, b in zip(
        jax.tree.leaves(_verify(old, ws, brown_args())),
        jax.tree.leaves(_verify(new, ws, brown_args())),
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert old.unknown_names == new.unknown_names and old.angles == new.angles
    assert old.coordinate_names == new.coordinate_names and old.units == new.units == {}
    np.testing.assert_array_equal(old.default_anchor_box(), new.default_anchor_box())
    with pytest.raises(TypeError, match="AbstractProblem"):
        dh.solve(object(), brown_args(), num_anchors=8)


def test_importing_the_package_switches_on_float64():
    # The documented rule (dockhomotopy/__init__.py): arrays made before the import keep
    # their dtype; afterwards the default float is float64, process-wide.
    code = (
        "import jax, jax.numpy as jnp; before = jnp.ones(1); "
        "assert not jax.config.jax_enable_x64; import dockhomotopy; "
        "print(before.dtype, jnp.ones(1).dtype, jax.config.jax_enable_x64)"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["float32", "float64", "True"]
    assert "jax_enable_x64" in dh.__doc__


@pytest.mark.parametrize(
    "alpha, turns",
    [([0.0, 0.5, 1.0], 0), ([0.0, 0.6, 0.6, 0.4, 1.0], 2), ([0.0, 0.7, 0.2, 0.9, 0.3, 1.0], 4)],
)
def test_alpha_turns(alpha, turns):
    assert dh.alpha_turns(np.asarray(alpha)) == turns
    points = dh.alpha_turning_points(np.asarray(alpha))
    assert points.size == turns
    # Each is a local maximum or minimum of alpha (a plateau counts at its last point).
    for i in points:
        before = next(a for a in reversed(alpha[:i]) if a != alpha[i])
        assert (alpha[i] - before) * (alpha[i] - alpha[i + 1]) > 0


def test_relations():
    from dockhomotopy._analysis import Solution, relate

    base = dict(w=np.zeros(3), residual=0.0, count=1)
    sols = [
        Solution(t_f=1.0, cost=2.0, q_f=np.array([0.0, 0.5, 1.0]), **base),
        Solution(t_f=1.0, cost=2.0, q_f=np.array([0.0, 1.0, 0.5]), **base),
        Solution(t_f=1.0, cost=9.0, q_f=np.array([0.0, 0.5 + 2 * np.pi, 1.0]), **base),
        Solution(t_f=2.0, cost=2.0, q_f=np.array([0.0, 0.5, 1.0]), **base),
    ]
    relate(sols, np.array([False, True, True]))
    assert (1, "mirror") in sols[0].related and (2, "winding") in sols[0].related
    assert all(j != 3 for j, _ in sols[0].related)
    assert sols[3].related == []


def test_sweep_table(tmp_path):
    p = BrownProblem()
    table = dh.sweep(
        p,
        brown_args,
        [0.0, 0.1],
        parameter="c",
        num_anchors=8,
        continuation=True,
        progress=False,
        classify=False,
    )
    assert [s["c"] for s in table.summaries] == [0.0, 0.1]
    best = table.best()
    assert len(best) == 2
    # Continuation: the c = 0 root (1, ..., 1) seeded the c = 0.1 run.
    assert table.reports[1].track.value.shape == (8, 5)
    np.testing.assert_allclose(
        np.asarray(table.reports[1].track.value[0]), best[1]["q_f"][0], atol=0.5
    )
    csv_path = table.to_csv(tmp_path / "sweep.csv")
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header == ["c", "rank", "t_f", "cost", "count", "kind", "residual"] + [
        f"q_f[w[{j}]]" for j in range(5)
    ]
    assert len(csv_path.read_text().splitlines()) == 1 + len(table.rows)
    validate_output(json.loads(table.to_json(tmp_path / "sweep.json")), "sweep_table")


def _brown_sweep(tmp_path, values, fail_at=None, **kwargs):
    # A sweep over c written to tmp_path/sweep.csv; `fail_at` interrupts it (as Ctrl-C
    # would) when that value comes up.
    def make_args(c):
        if c == fail_at:
            raise KeyboardInterrupt
        return brown_args(c)

    return dh.sweep(
        BrownProblem(),
        make_args,
        values,
        parameter="c",
        num_anchors=kwargs.pop("num_anchors", 4),
        continuation=True,
        progress=False,
        classify=False,
        out=tmp_path / "sweep.csv",
        **kwargs,
    )


def test_sweep_keeps_what_finished_and_resumes(tmp_path):
    values = [0.0, 0.05, 0.1, 0.15]
    whole = _brown_sweep(tmp_path / "whole", values)
    with pytest.raises(KeyboardInterrupt):
        _brown_sweep(tmp_path, values, fail_at=0.1)
    # Written after every value: the two finished ones survive the interruption.
    kept = dh.SweepTable.from_json(tmp_path / "sweep.json")
    assert [s["c"] for s in kept.summaries] == [0.0, 0.05]
    assert len((tmp_path / "sweep.csv").read_text().splitlines()) == 1 + len(kept.rows)
    # --resume solves only the rest, from the last finished value's solutions: the table an
    # uninterrupted sweep writes.
    resumed = _brown_sweep(tmp_path, values, resume=True)
    assert [s["c"] for s in resumed.summaries] == values and len(resumed.reports) == 2
    assert resumed.rows == whole.rows
    assert (tmp_path / "sweep.csv").read_text() == (tmp_path / "whole" / "sweep.csv").read_text()
    with pytest.raises(ValueError, match="other settings.*num_anchors"):
        _brown_sweep(tmp_path, values, resume=True, num_anchors=8)


def test_a_sweep_written_with_the_old_names_resumes(tmp_path):
    # Schema 1 wrote `tf`, `qf_0`, ... and a metadata block of the settings alone: such a
    # file is read in this schema's names, and a resumed sweep ends as an uninterrupted one.
    values = [0.0, 0.05, 0.1]
    whole = _brown_sweep(tmp_path / "whole", values)
    with pytest.raises(KeyboardInterrupt):
        _brown_sweep(tmp_path, values, fail_at=0.1)
    path = tmp_path / "sweep.json"
    payload = json.loads(path.read_text())
    for row in payload["rows"]:
        row["tf"] = row.pop("t_f")
        row.update({f"qf_{j}": x for j, x in enumerate(row.pop("q_f"))})
    payload["meta"] = {"settings": payload["meta"]["settings"]}
    path.write_text(json.dumps(payload))
    old = dh.SweepTable.from_json(path)
    assert old.rows and old.rows == whole.rows[: len(old.rows)]
    resumed = _brown_sweep(tmp_path, values, resume=True)
    assert resumed.rows == whole.rows and len(resumed.reports) == 1
    assert (tmp_path / "sweep.csv").read_text() == (tmp_path / "whole" / "sweep.csv").read_text()
    validate_output(json.loads(path.read_text()), "sweep_table")


def test_sweep_outputs_are_checked_before_any_work(tmp_path, monkeypatch):
    (tmp_path / "sweep.json").mkdir()
    (tmp_path / "sweep.csv").write_text("old\n")
    monkeypatch.setattr(dh._solve, "solve", lambda *a, **k: pytest.fail("work started"))
    with pytest.raises(ValueError, match="sweep.json: is a directory"):
        _brown_sweep(tmp_path, [0.0])
    assert (tmp_path / "sweep.csv").read_text() == "old\n"
    with pytest.raises(ValueError, match="`resume` needs `out`"):
        dh.sweep(BrownProblem(), brown_args, [0.0], resume=True, progress=False)


def test_an_interrupted_write_leaves_the_old_file(tmp_path, monkeypatch):
    row = {"c": 0.0, "rank": 0, "t_f": 1.0, "cost": 2.0, "count": 1, "kind": "unchecked"}
    table = dh.SweepTable("c", [row | {"residual": 0.0, "q_f": [1.0]}], [], [])
    path = table.to_csv(tmp_path / "sweep.csv")
    old = path.read_text()

    def interrupted(self, rows):
        raise KeyboardInterrupt

    bigger = dh.SweepTable("c", table.rows * 3, [], [])
    monkeypatch.setattr("csv.DictWriter.writerows", interrupted)
    with pytest.raises(KeyboardInterrupt):
        bigger.to_csv(path)
    assert path.read_text() == old
    assert [p.name for p in tmp_path.iterdir()] == ["sweep.csv"]  # no temporary file left
    monkeypatch.undo()
    # Interrupted after the new text is written, before the rename: the same.
    monkeypatch.setattr("dockhomotopy._files.os.fsync", lambda fd: interrupted(None, None))
    with pytest.raises(KeyboardInterrupt):
        bigger.to_json(tmp_path / "sweep.csv")
    assert path.read_text() == old
    assert [p.name for p in tmp_path.iterdir()] == ["sweep.csv"]


def test_bad_solve_arguments():
    p = BrownProblem()
    with pytest.raises(ValueError, match="num_anchors"):
        dh.solve(p, brown_args(), num_anchors=0)
    with pytest.raises(ValueError, match="high > low"):
        dh.solve(p, brown_args(), num_anchors=4, anchor_box=(np.ones(5), np.zeros(5)))


@pytest.mark.slow
def test_split_over_two_host_devices_matches_one():
    code = textwrap.dedent(
        """
        import jax, numpy as np
        import dockhomotopy as dh
        from tests.helpers import brown
        assert len(jax.devices()) == 2, jax.devices()
        # Several hundred lanes per device, concurrently (jaxlib's LAPACK deadlocked here),
        # an odd count (the devices' shares are padded).
        anchors = jax.random.uniform(jax.random.PRNGKey(6), (601, 5), minval=-1, maxval=1)
        two = dh.track_batch(brown, anchors)
        assert int(np.sum(np.asarray(two.succeeded))) == 601
        one = dh.track_batch(brown, anchors, devices=jax.devices()[:1])
        assert np.array_equal(np.asarray(two.succeeded), np.asarray(one.succeeded))
        assert list(two.result_names()) == list(one.result_names())
        assert np.max(np.abs(np.asarray(two.value) - np.asarray(one.value))) < 1e-12
        assert np.array_equal(np.asarray(two.stats["num_jac"]), np.asarray(one.stats["num_jac"]))
        # One device that is not the first: the batch runs there (the second device's share,
        # whose programs that device has compiled already), with the same answers.
        second = dh.track_batch(brown, anchors[301:], devices=jax.devices()[1:])
        assert second.value.devices() == {jax.devices()[1]}, second.value.devices()
        assert np.array_equal(np.asarray(second.value), np.asarray(two.value[301:]))
        # Under jit the split is a shard_map of single pools: the same answers.
        jitted = jax.jit(lambda a: dh.track_batch(brown, a))(anchors)
        assert np.max(np.abs(np.asarray(jitted.value) - np.asarray(one.value))) < 1e-12
        try:
            dh.track_batch(brown, anchors, solver=dh.NormalFlow(linear_solver=dh.LU()))
        except ValueError as e:
            assert "GaussJordan()" in str(e) and "CPU devices" in str(e), e
        else:
            raise AssertionError("LAPACK over two CPU devices was not refused")
        print("OK", int(np.sum(np.asarray(two.succeeded))))
        """
    )
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    env = dict(os.environ, XLA_FLAGS=flags.strip())
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith("OK")


def test_gradients_of_a_solution_by_implicit_function_theorem(example1_report):
    problem, args, report = example1_report
    w0 = jnp.asarray(report.best.w)
    cost = forward_differentiable(problem.cost)

    def args_of(p):
        a = dict(args)
        a["r0"] = a["r0"].at[2].set(p["beta"])
        a["v"] = p["v"]
        a["link_lengths"] = p["L"]
        return a

    @jax.jit
    def tf_and_cost(p):
        a = args_of(p)
        w = dh.track(problem.residual, w0, a).value
        return jnp.stack([w[-1], cost(w, a)])

    p0 = {"beta": args["r0"][2], "v": args["v"], "L": args["link_lengths"]}
    jac = jax.jacrev(tf_and_cost)(p0)
    grad_tf = jax.grad(lambda p: tf_and_cost(p)[0])(p0)
    np.testing.assert_allclose(np.asarray(grad_tf["beta"]), np.asarray(jac["beta"][0]), rtol=1e-12)
    h = 1e-5
    checks = [("beta", None), ("v", 0), ("v", 1), ("L", 0), ("L", 2)]
    for name, idx in checks:

        def shifted(step, name=name, idx=idx):
            p = dict(p0)
            p[name] = p[name] + step if idx is None else p[name].at[idx].add(step)
            return np.asarray(tf_and_cost(p))

        fd = (shifted(h) - shifted(-h)) / (2 * h)
        ad = np.asarray(jac[name] if idx is None else jac[name][:, idx])
        np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-9, err_msg=f"d/d{name}[{idx}]")


def test_solve_takes_the_tracker_as_solver_and_the_old_options_spelling_warns():
    # No tracking: what `solve` hands to `track_batch` for each spelling.
    from dockhomotopy._homotopy import _deprecated
    from dockhomotopy._solve import _tracker

    tracker = dh.NormalFlow(rtol=1e-6)
    assert _tracker(tracker, {"max_steps": 50}) == (tracker, {"max_steps": 50})
    assert _tracker(None, None) == (None, None)
    _deprecated.WARNED.discard("solve-options")
    with pytest.warns(DeprecationWarning, match="solver="):
        assert _tracker(None, tracker) == (tracker, None)
    solver, per_call = _tracker(None, {"rtol": 1e-6})
    assert solver == tracker and per_call is None
    with pytest.raises(ValueError, match="only"):
        _tracker(tracker, tracker)


def test_residuals_print_as_measured_or_below_1e16():
    from dockhomotopy._analysis import residual_text

    assert residual_text(0.0) == "< 1e-16"
    assert residual_text(3e-17) == "< 1e-16"
    assert residual_text(4.44e-16) == "4.4e-16"
    assert residual_text(2.5e-11) == "2.5e-11"
    assert residual_text(float("nan")) == "nan"
