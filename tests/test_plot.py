"""The figures: each renders to a PNG of the size asked for, with ink on it and the axes it
says it draws, and draws what it says it draws; the animation is read back frame by frame."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from PIL import Image

import dockhomotopy as dh
from dockhomotopy import plot

# A rendered figure with axes, lines and text is tens of kB; a blank one is a few.
MIN_PNG_BYTES = 5_000
DPI = 60


@pytest.fixture(scope="module")
def example1():
    # 8 anchors: the same compiled solver as the command-line tests' `solve --anchors 8`.
    problem, args = dh.example1(45.0)
    report = dh.solve(problem, args, num_anchors=8, key=jax.random.PRNGKey(0))
    assert report.best is not None
    return problem, args, report


def _check_png(fig, path, axes: int):
    """Saves `fig` as a PNG, reads it back and checks its size in pixels, that it is not
    blank, and that the figure holds `axes` axes."""
    assert isinstance(fig, Figure)
    assert len(fig.axes) == axes, [a.get_label() for a in fig.axes]
    fig.savefig(path, dpi=DPI)
    assert path.stat().st_size > MIN_PNG_BYTES, f"{path.name}: {path.stat().st_size} bytes"
    with Image.open(path) as image:
        assert image.format == "PNG"
        width, height = fig.get_size_inches() * DPI
        assert image.size == (round(width), round(height))
        pixels = np.asarray(image.convert("RGB"), float)
    # Ink: pixels that are not the white background, and more than a few colours of them.
    ink = np.any(pixels < 250, axis=-1)
    assert ink.mean() > 0.03, f"{path.name}: only {ink.mean():.1%} of the pixels are drawn"
    assert len(np.unique(pixels[ink].astype(int), axis=0)) > 20
    return pixels


def test_figures_show_in_jupyter():
    # IPython's PNG formatter is what a notebook calls for a cell's value; a bare Figure
    # without pyplot gives it nothing (the "<Figure size ...>" text of a fresh kernel).
    from IPython.core import formatters  # ipykernel, in the test extra, brings IPython

    png = formatters.PNGFormatter()
    assert png(Figure()) is None
    fig = plot.zero_curve(_curve([0.0, 0.5, 1.0]))
    data = png(fig)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > MIN_PNG_BYTES


def test_robot_snapshots(example1, tmp_path):
    problem, args, report = example1
    num = 6
    fig = plot.robot_snapshots(problem, report.best.w, args, num=num)
    _check_png(fig, tmp_path / "snapshots.png", axes=1)
    ax = fig.axes[0]
    t_f = report.best.t_f
    assert f"{t_f:.3f} s" in ax.get_title()
    assert ax.get_aspect() == 1.0
    # One line of links and one base marker per snapshot, then the paths and the star.
    arms = [line for line in ax.get_lines() if line.get_marker() == "o" and line.get_ls() == "-"]
    assert len(arms) == num
    star = next(line for line in ax.get_lines() if line.get_marker() == "*")
    dock = np.asarray(problem.target(t_f, args))
    np.testing.assert_allclose(np.ravel(star.get_xydata()), dock[:2], rtol=0, atol=1e-12)
    # The last snapshot's gripper is at the docking point; the first starts from C0 = 0.
    np.testing.assert_allclose(arms[-1].get_xydata()[-1], dock[:2], atol=1e-6)
    np.testing.assert_allclose(arms[0].get_xydata()[0], [0.0, 0.0], atol=1e-12)

    # A time tick at each arm's gripper, at the snapshot's instant.
    times = np.linspace(0.0, t_f, num)
    ticks = {t.get_text(): t.xy for t in ax.texts if t.get_text().endswith(" s")}
    for arm, t in zip(arms, times):
        np.testing.assert_allclose(ticks[f"{t:.2f} s"], arm.get_xydata()[-1], atol=1e-12)

    # The target at the same instants, in the arms' colours, as a docking port: the bottom
    # of its notch at r_t(t), the block beyond it along the target's orientation.
    ports = [p for p in ax.patches if isinstance(p, Polygon)]
    assert len(ports) == num
    for port, arm, t in zip(ports, arms, times):
        pose = np.asarray(problem.target(t, args))
        corners = port.get_xy()[:8]
        np.testing.assert_allclose(corners[5:7].mean(axis=0), pose[:2], atol=1e-9)
        along = corners[:4].mean(axis=0) - pose[:2]
        assert np.dot(along, [np.cos(pose[2]), np.sin(pose[2])]) > 0.9 * np.linalg.norm(along)
        np.testing.assert_allclose(port.get_facecolor(), arm.get_color(), atol=1e-12)

    # The base's path: for phi = |q_dot|^2 the extremals are straight lines q0 + q_dot(0) t
    # (C0 = 0). A caption says how far the base moved and why.
    (base,) = [line for line in ax.get_lines() if line.get_label() == "base path"]
    ts = np.linspace(0.0, t_f, len(base.get_xdata()))
    velocity = np.asarray(problem.split(report.best.w).qdot0)[:2]
    np.testing.assert_allclose(base.get_xydata(), ts[:, None] * velocity, atol=1e-9)
    moved = t_f * np.linalg.norm(velocity)
    assert moved > 0.1
    (caption,) = [t for t in ax.texts if "base" in t.get_text()]
    assert f"moves {moved:.3g} m" in caption.get_text()
    assert "part of q and of the cost" in caption.get_text().replace("\n", " ")


def test_robot_snapshots_into_given_axes(example1):
    problem, args, report = example1
    fig = Figure()
    ax = fig.add_subplot()
    assert plot.robot_snapshots(problem, report.best.w, args, num=2, ax=ax, caption="") is fig
    assert len(fig.axes) == 1
    assert not [t for t in ax.texts if "base" in t.get_text()]


def test_robot_snapshots_rejects_bad_input(example1):
    problem, args, report = example1
    with pytest.raises(ValueError, match="num"):
        plot.robot_snapshots(problem, report.best.w, args, num=1)
    w = np.asarray(report.best.w).copy()
    w[-1] = -1.0
    with pytest.raises(ValueError, match="t_f"):
        plot.robot_snapshots(problem, w, args)


def test_animate_writes_a_gif(example1, tmp_path):
    problem, args, report = example1
    path = tmp_path / "docking.gif"
    frames, dpi = 4, 20
    assert plot.animate(problem, report.best.w, args, path, frames=frames, dpi=dpi) == path
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == frames
        assert gif.size == (round(5.5 * dpi), round(5.0 * dpi))
        shots = []
        for k in range(frames):
            gif.seek(k)
            shots.append(np.asarray(gif.convert("RGB"), float))
    # The arm moves: no two frames alike; the scratch file is gone.
    for a, b in zip(shots, shots[1:]):
        assert np.abs(a - b).max() > 50
    assert [p.name for p in tmp_path.iterdir()] == ["docking.gif"]


def test_animate_rejects_bad_input(example1, tmp_path):
    problem, args, report = example1
    w = report.best.w
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        plot.animate(problem, w, args, tmp_path / "docking.png")
    with pytest.raises(ValueError, match="frames"):
        plot.animate(problem, w, args, tmp_path / "docking.gif", frames=1)
    (tmp_path / "folder.gif").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        plot.animate(problem, w, args, tmp_path / "folder.gif")
    (tmp_path / "folder.gif").rmdir()
    if not animation.writers.is_available("ffmpeg"):
        with pytest.raises(ValueError, match="ffmpeg"):
            plot.animate(problem, w, args, tmp_path / "docking.mp4")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("field", ["t_f", "tf", "cost"])
def test_solution_histogram(example1, field, tmp_path):
    _, _, report = example1
    fig = plot.solution_histogram(report, field=field)
    _check_png(fig, tmp_path / f"hist_{field}.png", axes=1)
    ax = fig.axes[0]
    heights = sum(patch.get_height() for patch in ax.patches)
    assert heights == report.reached
    value = report.best.cost if field == "cost" else report.best.t_f
    (vline,) = [line for line in ax.get_lines() if line.get_ls() == "--"]
    assert vline.get_xdata()[0] == pytest.approx(value, rel=1e-12)
    assert f"{report.reached}/{report.anchors}" in ax.get_title()
    assert ax.get_xlabel() == (plot._COST_LABEL if field == "cost" else "final time $t_f$ [s]")
    assert ax.get_ylabel().startswith("anchors")


def test_solution_histogram_rejects_unknown_field(example1):
    with pytest.raises(ValueError, match="field"):
        plot.solution_histogram(example1[2], field="q_f")


def _curve(alpha, s=None):
    alpha = np.asarray(alpha, float)
    n = alpha.size
    s = np.linspace(0.0, 3.0, n) if s is None else np.asarray(s, float)
    y = np.stack([alpha, np.linspace(0.0, 2.0, n), np.cos(np.arange(n))], axis=1)
    pad = 4  # rows past `count` are NaN in a recorded curve
    y = np.concatenate([y, np.full((pad, 3), np.nan)])
    s = np.concatenate([s, np.full(pad, np.nan)])
    return dh.Curve(s=jnp.asarray(s), y=jnp.asarray(y), count=jnp.asarray(n, jnp.int32))


def _markers(ax):
    return [line for line in ax.get_lines() if line.get_marker() == "o"]


def test_zero_curve_counts_turns_and_draws_a_component(tmp_path):
    # Up, down, up, down, up: alpha turns back 4 times before reaching 1.
    alpha = [0.0, 0.3, 0.6, 0.4, 0.2, 0.5, 0.9, 0.7, 0.8, 1.0]
    fig = plot.zero_curve(_curve(alpha), component="b", names=["a", "b"], zoom=0)
    _check_png(fig, tmp_path / "zero_curve.png", axes=2)
    ax, twin = fig.axes
    assert "α turns back 4 times" in ax.get_title()
    assert "reaches α = 1" in ax.get_title()
    assert "α" in ax.get_ylabel()
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), alpha)
    (turns,) = _markers(ax)
    np.testing.assert_array_equal(turns.get_ydata(), [0.6, 0.2, 0.9, 0.7])
    np.testing.assert_allclose(twin.get_lines()[0].get_ydata(), np.cos(np.arange(len(alpha))))
    assert twin.get_ylabel() == "b"


def test_zero_curve_zooms_on_the_turning_stretches(tmp_path):
    # alpha rises from 0 to 1 with two small back-and-forths, near s = 2 and near s = 8:
    # invisible at alpha's full scale, so each gets a zoomed panel.
    s = np.linspace(0.0, 10.0, 21)
    alpha = s / 10.0
    alpha[5] = 0.19  # 0.15, 0.2, 0.19, 0.3: turns at s = 2.0 (a maximum) and s = 2.5
    alpha[17] = 0.79  # and at s = 8.0 and s = 8.5
    fig = plot.zero_curve(_curve(alpha, s), component=1, names=["a", "t_f"])
    _check_png(fig, tmp_path / "zoomed.png", axes=4)
    ax, twin, left, right = fig.axes
    assert "α turns back 4 times" in ax.get_title()
    assert twin.get_ylabel() == "final time $t_f$ [s]"
    for panel, turns in ((left, [4, 5]), (right, [16, 17])):
        (marks,) = _markers(panel)
        np.testing.assert_array_equal(marks.get_xdata(), s[turns])
        np.testing.assert_array_equal(marks.get_ydata(), alpha[turns])
        # Zoomed: the panel spans a small part of alpha's range and of the arc length.
        lo, hi = panel.get_ylim()
        assert hi - lo < 0.3
        assert lo <= alpha[turns].min() and alpha[turns].max() <= hi
        assert np.ptp(panel.get_xlim()) < 0.5 * np.ptp(s)
        assert "2 turning points" in panel.get_title()
    # The full curve shades the zoomed stretches and letters them.
    assert {t.get_text() for t in ax.texts} == {"A", "B"}
    assert len(ax.patches) == 2


def test_zero_curve_from_a_tracked_path(tmp_path):
    # A real recorded curve, of a small problem so that it compiles quickly.
    fn = lambda w, args: jnp.stack([w[0] ** 3 - 2.0 * w[0] + w[1], w[1] - 0.5])
    result = dh.track(fn, jnp.array([0.3, -0.2]), solver=dh.NormalFlow(record=200))
    assert bool(result.succeeded)
    fig = plot.zero_curve(result)
    (line,) = fig.axes[0].get_lines()[:1]
    alpha = line.get_ydata()
    assert alpha[0] == pytest.approx(0.0, abs=1e-12)
    assert alpha[-1] == pytest.approx(1.0, abs=1e-10)
    # One zoomed panel per stretch of turning points (none when alpha is monotone).
    turns, heading = 0, 0.0
    for step in np.diff(alpha):
        if step != 0.0:
            turns += heading != 0.0 and np.sign(step) != heading
            heading = np.sign(step)
    marked = sum(len(m.get_xdata()) for m in _markers(fig.axes[0]))
    assert marked == turns
    assert (len(fig.axes) == 1) == (turns == 0)
    _check_png(fig, tmp_path / "tracked.png", axes=len(fig.axes))


def test_turning_points_agree_with_the_analysis_layer():
    # The figure marks `dh.alpha_turning_points`, whose number `dh.alpha_turns` counts: the
    # sign changes of the non-zero steps in alpha.
    rng = np.random.default_rng(0)
    for alpha in [np.cumsum(rng.normal(size=50)), np.repeat(rng.normal(size=20), 2), [0.0, 1.0]]:
        steps = np.sign(np.diff(alpha))
        steps = steps[steps != 0]
        expected = int(np.sum(steps[1:] != steps[:-1]))
        assert dh.alpha_turning_points(alpha).size == dh.alpha_turns(alpha) == expected


def test_zero_curve_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown component"):
        plot.zero_curve(_curve([0.0, 1.0]), component="nope")
    with pytest.raises(ValueError, match="out of range"):
        plot.zero_curve(_curve([0.0, 1.0]), component=5)
    with pytest.raises(ValueError, match="no recorded curve"):
        plot.zero_curve(None)
    with pytest.raises(ValueError, match="zoom"):
        plot.zero_curve(_curve([0.0, 1.0]), zoom=-1)


@pytest.mark.parametrize("tf_key", ["tf", "t_f"])
def test_sweep_plot(tf_key, tmp_path):
    rows = [
        {"beta_deg": b, "rank": rank, tf_key: tf, "cost": cost, "count": 1, "kind": "minimum"}
        for b, rank, tf, cost in [
            (0.0, 0, 0.9, 4.0),
            (0.0, 1, 1.7, 9.0),
            (15.0, 0, 0.95, 3.5),
            (30.0, 0, 0.97, 3.4),
        ]
    ]
    table = dh.SweepTable(parameter="beta_deg", rows=rows, summaries=[], reports=[])
    fig = plot.sweep_plot(table)
    _check_png(fig, tmp_path / "sweep.png", axes=2)
    ax, twin = fig.axes
    best = [line for line in ax.get_lines() if line.get_label() == "$t_f$, lowest cost"]
    np.testing.assert_array_equal(best[0].get_xdata(), [0.0, 15.0, 30.0])
    np.testing.assert_array_equal(best[0].get_ydata(), [0.9, 0.95, 0.97])
    np.testing.assert_array_equal(twin.get_lines()[0].get_ydata(), [4.0, 3.5, 3.4])
    others = [line for line in ax.get_lines() if line.get_label() == "$t_f$, other solutions"]
    np.testing.assert_array_equal(others[0].get_ydata(), [1.7])
    # Every axis says what it shows, in which unit.
    assert ax.get_xlabel() == "target orientation β [deg]"
    assert ax.get_ylabel() == "final time $t_f$ [s]"
    assert twin.get_ylabel().startswith("cost") and "SI units" in twin.get_ylabel()


def test_sweep_plot_labels_other_parameters():
    rows = [{"gamma": 1.0, "rank": 0, "tf": 1.0, "cost": 2.0}]
    table = dh.SweepTable(parameter="gamma", rows=rows, summaries=[], reports=[])
    assert plot.sweep_plot(table).axes[0].get_xlabel() == "gamma"
    fig = plot.sweep_plot(table, xlabel="link length $L_3$ [m]")
    assert fig.axes[0].get_xlabel() == "link length $L_3$ [m]"
    empty = dh.SweepTable(parameter="beta_deg", rows=[], summaries=[], reports=[])
    assert plot.sweep_plot(empty).axes[0].get_xlabel() == "target orientation β [deg]"


def test_plot_is_an_attribute_of_the_package():
    import dockhomotopy as dh
    import dockhomotopy.plot as plot_module

    assert dh.plot is plot_module
    assert callable(dh.plot.animate)
