"""The figures: each renders to a non-trivial PNG and draws what it says it draws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib.figure import Figure

import dockhomotopy as dh
from dockhomotopy import plot

# A rendered figure with axes, lines and text is tens of kB; a blank one is a few.
MIN_PNG_BYTES = 5_000


@pytest.fixture(scope="module")
def example1():
    # 8 anchors: the same compiled solver as the command-line tests' `solve --anchors 8`.
    problem, args = dh.example1(45.0)
    report = dh.solve(problem, args, num_anchors=8, key=jax.random.PRNGKey(0))
    assert report.best is not None
    return problem, args, report


def _save(fig, path):
    assert isinstance(fig, Figure)
    fig.savefig(path, dpi=80)
    size = path.stat().st_size
    assert size > MIN_PNG_BYTES, f"{path.name} is only {size} bytes"
    return size


def test_robot_snapshots(example1, tmp_path):
    problem, args, report = example1
    num = 6
    fig = plot.robot_snapshots(problem, report.best.w, args, num=num)
    _save(fig, tmp_path / "snapshots.png")
    ax = fig.axes[0]
    assert f"{report.best.t_f:.3f} s" in ax.get_title()
    assert ax.get_aspect() == 1.0
    # One line of links and one base marker per snapshot, then the two paths and the star.
    arms = [line for line in ax.get_lines() if line.get_marker() == "o" and line.get_ls() == "-"]
    assert len(arms) == num
    star = next(line for line in ax.get_lines() if line.get_marker() == "*")
    dock = np.asarray(problem.target(report.best.t_f, args))[:2]
    np.testing.assert_allclose(np.ravel(star.get_xydata()), dock, rtol=0, atol=1e-12)
    # The last snapshot's gripper is at the docking point; the first starts from C0 = 0.
    np.testing.assert_allclose(arms[-1].get_xydata()[-1], dock, atol=1e-6)
    np.testing.assert_allclose(arms[0].get_xydata()[0], [0.0, 0.0], atol=1e-12)


def test_robot_snapshots_into_given_axes(example1):
    problem, args, report = example1
    fig = Figure()
    ax = fig.add_subplot()
    assert plot.robot_snapshots(problem, report.best.w, args, num=2, ax=ax) is fig
    assert len(fig.axes) == 1


def test_robot_snapshots_rejects_bad_input(example1):
    problem, args, report = example1
    with pytest.raises(ValueError, match="num"):
        plot.robot_snapshots(problem, report.best.w, args, num=1)
    w = np.asarray(report.best.w).copy()
    w[-1] = -1.0
    with pytest.raises(ValueError, match="t_f"):
        plot.robot_snapshots(problem, w, args)


@pytest.mark.parametrize("field", ["tf", "cost"])
def test_solution_histogram(example1, field, tmp_path):
    _, _, report = example1
    fig = plot.solution_histogram(report, field=field)
    _save(fig, tmp_path / f"hist_{field}.png")
    ax = fig.axes[0]
    heights = sum(patch.get_height() for patch in ax.patches)
    assert heights == report.reached
    value = report.best.t_f if field == "tf" else report.best.cost
    (vline,) = [line for line in ax.get_lines() if line.get_ls() == "--"]
    assert vline.get_xdata()[0] == pytest.approx(value, rel=1e-12)
    assert f"{report.reached}/{report.anchors}" in ax.get_title()


def test_solution_histogram_rejects_unknown_field(example1):
    with pytest.raises(ValueError, match="field"):
        plot.solution_histogram(example1[2], field="q_f")


def _curve(alpha):
    alpha = np.asarray(alpha, float)
    n = alpha.size
    y = np.stack([alpha, np.linspace(0.0, 2.0, n), np.cos(np.arange(n))], axis=1)
    pad = 4  # rows past `count` are NaN in a recorded curve
    y = np.concatenate([y, np.full((pad, 3), np.nan)])
    s = np.concatenate([np.linspace(0.0, 3.0, n), np.full(pad, np.nan)])
    return dh.Curve(s=jnp.asarray(s), y=jnp.asarray(y), count=jnp.asarray(n, jnp.int32))


def test_zero_curve_counts_turns_and_draws_a_component(tmp_path):
    # Up, down, up, down, up: alpha turns back 4 times before reaching 1.
    alpha = [0.0, 0.3, 0.6, 0.4, 0.2, 0.5, 0.9, 0.7, 0.8, 1.0]
    fig = plot.zero_curve(_curve(alpha), component="b", names=["a", "b"])
    _save(fig, tmp_path / "zero_curve.png")
    ax, twin = fig.axes
    assert "turns back 4 times" in ax.get_title()
    assert "reaches alpha = 1" in ax.get_title()
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), alpha)
    np.testing.assert_allclose(twin.get_lines()[0].get_ydata(), np.cos(np.arange(len(alpha))))
    assert twin.get_ylabel() == "b"


def test_zero_curve_from_a_tracked_path(tmp_path):
    # A real recorded curve, of a small problem so that it compiles quickly.
    fn = lambda w, args: jnp.stack([w[0] ** 3 - 2.0 * w[0] + w[1], w[1] - 0.5])
    result = dh.track(fn, jnp.array([0.3, -0.2]), options=dh.NormalFlow(record=200))
    assert bool(result.success)
    fig = plot.zero_curve(result)
    _save(fig, tmp_path / "tracked.png")
    (line,) = fig.axes[0].get_lines()[:1]
    alpha = line.get_ydata()
    assert alpha[0] == pytest.approx(0.0, abs=1e-12)
    assert alpha[-1] == pytest.approx(1.0, abs=1e-10)
    assert len(fig.axes) == 1


def test_zero_curve_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown component"):
        plot.zero_curve(_curve([0.0, 1.0]), component="nope")
    with pytest.raises(ValueError, match="out of range"):
        plot.zero_curve(_curve([0.0, 1.0]), component=5)
    with pytest.raises(ValueError, match="no recorded curve"):
        plot.zero_curve(None)


def test_sweep_plot(tmp_path):
    rows = [
        {"beta_deg": b, "rank": rank, "tf": tf, "cost": cost, "count": 1, "kind": "minimum"}
        for b, rank, tf, cost in [
            (0.0, 0, 0.9, 4.0),
            (0.0, 1, 1.7, 9.0),
            (15.0, 0, 0.95, 3.5),
            (30.0, 0, 0.97, 3.4),
        ]
    ]
    table = dh.SweepTable(parameter="beta_deg", rows=rows, summaries=[], reports=[])
    fig = plot.sweep_plot(table)
    _save(fig, tmp_path / "sweep.png")
    ax, twin = fig.axes
    best = [line for line in ax.get_lines() if line.get_label() == "t_f, lowest cost"]
    np.testing.assert_array_equal(best[0].get_xdata(), [0.0, 15.0, 30.0])
    np.testing.assert_array_equal(best[0].get_ydata(), [0.9, 0.95, 0.97])
    np.testing.assert_array_equal(twin.get_lines()[0].get_ydata(), [4.0, 3.5, 3.4])
    others = [line for line in ax.get_lines() if line.get_label() == "t_f, other solutions"]
    np.testing.assert_array_equal(others[0].get_ydata(), [1.7])
    assert ax.get_xlabel() == "beta_deg"
