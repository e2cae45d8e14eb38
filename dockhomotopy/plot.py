"""Figures of what the package computes: the arm's motion against the target's (the paper's
Figures 3-6), a homotopy zero curve (Figure 7), where the anchors' curves led, sweeps, and an
animation of the docking.

Every function draws with Matplotlib's object API and returns the `Figure`; none uses pyplot,
so they work under any backend, including none (save with `fig.savefig(path)`), and a script
that makes many figures holds none of them open. In Jupyter a returned figure shows as a PNG
image, as a pyplot figure would. Pass `ax` (e.g. from `pyplot.subplots()`) to draw into an
existing axes instead of a new figure (and `pyplot.show()` to see it in a window from a
script).
"""

from __future__ import annotations

import io
import tempfile
import textwrap
from collections.abc import Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

try:
    import matplotlib
    from matplotlib import animation
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Polygon
except ImportError as e:
    raise ImportError(
        "dockhomotopy.plot needs matplotlib, which is not installed: "
        "pip install 'dockhomotopy[plot]'"
    ) from e

from dockhomotopy import (
    FreeFloatingManipulator,
    alpha_turning_points,
    check_writable,
    write_bytes,
)

__all__ = [
    "robot_snapshots",
    "zero_curve",
    "solution_histogram",
    "sweep_plot",
    "animate",
    "check_animation_path",
]


# Axis labels with units: of what every solution has, of unknowns (by name, as in
# `problem.unknown_names`) and of the parameters this package's sweeps use.
_TF_LABEL = "final time $t_f$ [s]"
_COST_LABEL = "cost $L = \\int_0^{t_f} \\varphi\\,dt$ (SI units, angles in rad)"
_UNKNOWN_LABELS = {"t_f": _TF_LABEL}
_PARAMETER_LABELS = {"beta_deg": "target orientation β [deg]"}


class _NotebookFigure(Figure):
    # A bare Figure has no pyplot manager, so Jupyter's inline backend never draws it and a
    # fresh kernel shows only "<Figure size ...>". IPython asks an object for `_repr_png_`
    # when no formatter is registered for its type; with one (after pyplot has drawn in the
    # kernel) that formatter is used instead. Either way the figure is shown once.
    def __repr__(self) -> str:
        # "<Figure size 900x600 with 1 Axes>", as for any Figure.
        return super().__repr__().replace(type(self).__name__, "Figure", 1)

    def _repr_png_(self) -> bytes:
        buffer = io.BytesIO()
        self.savefig(buffer, format="png", bbox_inches="tight")
        return buffer.getvalue()


def _figure(figsize: tuple[float, float]) -> Figure:
    return _NotebookFigure(figsize=figsize, layout="constrained")


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax
    # A bare Figure (not pyplot's) owns no GUI window and is freed with its last reference.
    fig = _figure(figsize)
    return fig, fig.add_subplot()


@eqx.filter_jit
def _motion(problem, w, args, ts):
    traj = problem.trajectory(w, args, ts)
    target = jax.vmap(lambda t: problem.target(t, args))(ts)
    return traj, target


class _Motion:
    # The sampled motion that `w` shoots, as NumPy arrays: times (T,), configurations
    # (T, n), end-effector vectors (T, r), target poses (T, p) and the arm's points
    # (T, k + 1, 2), base first.
    def __init__(self, problem, w, args, samples: int, caller: str):
        w = jnp.asarray(w, jnp.float64)
        t_f = float(problem.split(w).t_f)
        if not (np.isfinite(t_f) and t_f > 0):
            raise ValueError(f"{caller}: w has final time {t_f}; need a finite t_f > 0")
        traj, target = _motion(problem, w, args, jnp.linspace(0.0, t_f, samples))
        self.t_f = t_f
        self.ts = np.asarray(traj.ts)
        self.q = np.asarray(traj.q)
        self.r = np.asarray(traj.r)
        self.target = np.asarray(target)
        if not np.all(np.isfinite(self.q)):
            raise ValueError(f"{caller}: the extremal could not be integrated (non-finite q)")
        self.robot = problem.robot
        self.joints = np.asarray(problem.robot.joint_positions(jnp.asarray(self.q), args))

    @property
    def base(self) -> np.ndarray:
        return self.joints[:, 0]

    @property
    def span(self) -> float:
        # The size of the drawing, to size markers and the docking port in data units.
        points = np.concatenate([self.joints.reshape(-1, 2), self.target[:, :2]])
        return float(max(np.ptp(points, axis=0).max(), 1e-12))

    def at(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Configurations (F, n) and target poses (F, p) at times `ts`, linearly
        interpolated between the samples (for animation frames between them)."""
        q = np.stack([np.interp(ts, self.ts, col) for col in self.q.T], axis=-1)
        target = np.stack([np.interp(ts, self.ts, col) for col in self.target.T], axis=-1)
        return q, target


def _port_outline(xy, psi: float, size: float) -> np.ndarray:
    """The corners (8, 2) of a docking port of length `size`: a block whose notch opens
    against the direction psi, the notch's bottom at `xy`.

    A gripper with orientation psi docks by entering the notch along psi, so the block lies
    beyond the docking point and its opening faces the arm.
    """
    depth, half, notch = 0.3 * size, 0.45 * size, 0.15 * size
    local = np.array(
        [
            (-depth, -half),
            (size - depth, -half),
            (size - depth, half),
            (-depth, half),
            (-depth, notch),
            (0.0, notch),
            (0.0, -notch),
            (-depth, -notch),
        ]
    )
    c, s = np.cos(psi), np.sin(psi)
    return np.asarray(xy)[:2] + local @ np.array([[c, s], [-s, c]])


def _base_caption(motion: _Motion) -> str:
    start, end = motion.base[0], motion.base[-1]
    moved = float(np.linalg.norm(end - start))
    if isinstance(motion.robot, FreeFloatingManipulator):
        return (
            f"The base (squares, dash-dotted path) moves {moved:.3g} m, from "
            f"({start[0]:.3g}, {start[1]:.3g}) m to ({end[0]:.3g}, {end[1]:.3g}) m: it floats "
            "freely, and recoils as the arm swings so that the centre of mass stays put."
        )
    return (
        f"The base (squares, dash-dotted path) moves {moved:.3g} m, from "
        f"({start[0]:.3g}, {start[1]:.3g}) m to ({end[0]:.3g}, {end[1]:.3g}) m: its position "
        "is part of q and of the cost, so the optimal motion moves it along with the joints "
        "instead of holding it still."
    )


def robot_snapshots(
    problem,
    w,
    args,
    num: int = 8,
    ax: Axes | None = None,
    *,
    samples: int = 201,
    title: str | None = None,
    caption: str | None = None,
) -> Figure:
    """The arm at `num` instants of the motion that `w` shoots, with the end-effector's path,
    the base's path and the target's path r_t(t), t in [0, t_f] (the paper's Figures 3-6).

    Each snapshot draws the base (a square) and the links (lines through the joints),
    shaded from light (t = 0) to dark (t = t_f), with its time written at the gripper. The
    target is drawn at the same instants in the same shade, as a small docking port (a
    notched block) turned to its orientation (the third entry of r_t, when there is one),
    so that the gripper docks by entering the notch; the docking point r_t(t_f) is a star.
    The end-effector's path is dashed, the target's path red, the base's path dash-dotted
    green; a free-floating base's fixed centre of mass is a black cross. When the base moves,
    a caption under the axes says how far and why.

    **Arguments:**

    - `problem`: a [`dockhomotopy.DockingProblem`][] (anything with `trajectory(w, args,
        ts)`, `split(w).t_f`, `target(t, args)` and a `robot` with `joint_positions(q,
        args)`, such as [`dockhomotopy.PlanarManipulator`][]).
    - `w`: the unknowns of a solution, e.g. `report.best.w`.
    - `args`: the problem's parameters.
    - `num`: how many snapshots (at least 2: the first at t = 0, the last at t_f).
    - `ax`: draw into this axes; default a new figure.
    - `samples`: time samples for the drawn paths.
    - `title`: the title; default "Optimal robot trajectory, final time = ... s".
    - `caption`: the text under the axes; default the base's displacement and why it moves
        (none when the base stays put); `""` for none.

    **Returns:**

    The Matplotlib `Figure`.
    """
    if num < 2:
        raise ValueError(f"robot_snapshots: num must be at least 2, got {num}")
    # Snapshot times are part of the sample grid, so the arm lands exactly on the paths.
    stride = max(1, (samples - 1) // (num - 1))
    samples = stride * (num - 1) + 1
    motion = _Motion(problem, w, args, samples, "robot_snapshots")
    t_f, joints, target = motion.t_f, motion.joints, motion.target
    snaps = np.arange(0, samples, stride)
    span = motion.span

    fig, ax = _axes(ax, (9.0, 6.0))
    colours = matplotlib.colormaps["Blues"](np.linspace(0.35, 1.0, num))
    for k, (i, colour) in enumerate(zip(snaps, colours)):
        pts = joints[i]
        label = None
        if k == 0:
            label = "arm at t = 0"
        elif k == num - 1:
            label = f"arm at t_f = {t_f:.3f} s"
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=colour, lw=2.0, ms=3.0, label=label, zorder=3)
        ax.plot(pts[0, 0], pts[0, 1], "s", color=colour, ms=8.0, zorder=3)
        ax.annotate(
            f"{motion.ts[i]:.2f} s",
            xy=tuple(pts[-1]),
            xytext=(4, -10),
            textcoords="offset points",
            fontsize=7,
            color=tuple(0.85 * colour[:3]),
            zorder=6,
        )
    base = motion.base
    ax.plot(base[:, 0], base[:, 1], "-.", color="tab:green", lw=1.2, label="base path")
    if isinstance(problem.robot, FreeFloatingManipulator):
        com = np.asarray(problem.robot.centre_of_mass(args))
        ax.plot(*com, "x", color="k", ms=9, mew=2, label="centre of mass (fixed)", zorder=5)
    ax.plot(motion.r[:, 0], motion.r[:, 1], "--", color="0.3", lw=1.2, label="end-effector path")
    ax.plot(target[:, 0], target[:, 1], "-", color="tab:red", lw=2.0, label="target path r_t(t)")
    oriented = target.shape[1] >= 3
    for k, (i, colour) in enumerate(zip(snaps, colours)):
        if oriented:
            # The pose's third entry is the target's orientation psi_t: what the gripper matches.
            size = (0.055 if k == num - 1 else 0.035) * span
            outline = _port_outline(target[i], target[i, 2], size)
            ax.add_patch(Polygon(outline, closed=True, fc=colour, ec="tab:red", lw=1.0, zorder=4))
            ax.update_datalim(outline)
        else:
            ax.plot(target[i, 0], target[i, 1], "o", mfc=colour, mec="tab:red", ms=7, zorder=4)
    ax.plot(
        target[-1, 0],
        target[-1, 1],
        "*",
        color="tab:red",
        ms=12.0,
        mec="k",
        label="docking point r_t(t_f)",
        zorder=5,
    )
    handles, _ = ax.get_legend_handles_labels()
    what = ",\nas a docking port whose notch faces the gripper" if oriented else ""
    handles.append(
        Patch(fc=colours[num // 2], ec="tab:red", label=f"target at the same instants{what}")
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"Optimal robot trajectory, final time = {t_f:.3f} s")
    # Beside the axes: inside, it would hide part of the motion whatever its place.
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    if caption is None:
        moved = np.linalg.norm(base - base[0], axis=-1).max()
        caption = _base_caption(motion) if moved > 1e-3 * span else ""
    if caption:
        ax.annotate(
            textwrap.fill(caption, 95),
            xy=(0.5, 0.0),
            xycoords=ax.xaxis.label,
            xytext=(0, -6),
            textcoords="offset points",
            ha="center",
            va="top",
            fontsize="small",
        )
    return fig


def _component_index(component: int | str, names: Sequence[str] | None, size: int) -> int:
    if isinstance(component, str):
        if names is None or component not in names:
            raise ValueError(
                f"zero_curve: unknown component {component!r}; pass `names` "
                f"(e.g. problem.unknown_names) or an index in [0, {size})"
            )
        return list(names).index(component)
    index = int(component)
    if not -size <= index < size:
        raise ValueError(f"zero_curve: component {component} out of range for w of size {size}")
    return index % size


def _turning_stretches(s: np.ndarray, turns: np.ndarray, most: int) -> list[np.ndarray]:
    # Turning points closer than a tenth of the arc length form one stretch; at most `most`
    # stretches, split at the widest gaps.
    if turns.size == 0:
        return []
    gaps = np.diff(s[turns])
    splits = np.flatnonzero(gaps > 0.1 * (s[-1] - s[0]))
    if splits.size > most - 1:
        splits = np.sort(splits[np.argsort(gaps[splits])[::-1][: most - 1]])
    return np.split(turns, splits + 1)


def zero_curve(
    curve,
    component: int | str | None = None,
    ax: Axes | None = None,
    *,
    names: Sequence[str] | None = None,
    title: str | None = None,
    zoom: int = 3,
) -> Figure:
    """A homotopy zero curve: α against arc length (the paper's Figure 7), its turning
    points in α marked, and optionally one component of w against arc length on a second
    axis.

    Turns in α are often small beside α's range of [0, 1], so a new figure gets a row of
    zoomed panels under the curve, one per stretch where α turns back (the stretches are
    shaded and lettered on the full curve), each scaled to the α it spans.

    **Arguments:**

    - `curve`: a [`dockhomotopy.Curve`][] from `dh.track(..., solver=dh.NormalFlow(record=R))`
        (or the `TrackResult` holding it). One curve, not a batch.
    - `component`: an index into w, or a name from `names`; default none. `"t_f"` is drawn
        in seconds.
    - `ax`: draw the full curve into this axes (no zoomed panels); default a new figure.
    - `names`: labels of the entries of w (e.g. `problem.unknown_names`).
    - `title`: the title; default says how often α turned back.
    - `zoom`: at most this many zoomed panels (0 for none).

    **Returns:**

    The Matplotlib `Figure`.
    """
    curve = getattr(curve, "curve", curve)
    if curve is None:
        raise ValueError("zero_curve: no recorded curve; track with NormalFlow(record=R), R > 0")
    if int(zoom) < 0:
        raise ValueError(f"zero_curve: zoom must be a count of panels >= 0, got {zoom}")
    s, y = np.asarray(curve.s), np.asarray(curve.y)
    if s.ndim != 1:
        raise ValueError(f"zero_curve: expected one curve, got a batch of shape {s.shape[:-1]}")
    count = int(curve.count)
    if count < 2:
        raise ValueError(f"zero_curve: the curve has {count} recorded point(s); need at least 2")
    s, y = s[:count], y[:count]
    alpha = y[:, 0]
    if component is not None:
        j = _component_index(component, names, y.shape[1] - 1)
        name = names[j] if names is not None else f"w[{j}]"
        label = _UNKNOWN_LABELS.get(name, name)
    turns = alpha_turning_points(alpha)  # indices: the markers and the zoomed stretches
    num_turns = turns.size  # the count the title gives
    stretches = _turning_stretches(s, turns, int(zoom)) if ax is None and zoom else []

    if ax is None:
        fig = _figure((7.5, 6.0) if stretches else (7.5, 4.5))
        grid = fig.add_gridspec(
            2 if stretches else 1,
            max(len(stretches), 1),
            height_ratios=([3, 2] if stretches else [1]),
        )
        ax = fig.add_subplot(grid[0, :])
    else:
        fig = ax.figure
    (line,) = ax.plot(s, alpha, "-", color="tab:blue", lw=1.5, label="α")
    handles = [line]
    if turns.size:
        handles += ax.plot(
            s[turns],
            alpha[turns],
            "o",
            mfc="none",
            mec="tab:red",
            ms=5,
            label=f"turning points of α ({num_turns})",
        )
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.axhline(0.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("arc length s")
    ax.set_ylabel("homotopy parameter α", color="tab:blue")
    ax.grid(True, alpha=0.3)
    letters = "ABCDEFGHIJ"
    windows = []
    for letter, group in zip(letters, stretches):
        # The recorded points next to the stretch's first and last turns frame it.
        lo, hi = max(group[0] - 1, 0), min(group[-1] + 1, count - 1)
        windows.append((lo, hi))
        ax.axvspan(s[lo], s[hi], color="0.85", zorder=0)
        ax.annotate(
            letter,
            xy=(0.5 * (s[lo] + s[hi]), 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(0, -2),
            textcoords="offset points",
            ha="center",
            va="top",
            fontsize="small",
            fontweight="bold",
        )
    if component is not None:
        twin = ax.twinx()
        handles += twin.plot(s, y[:, 1 + j], "-", color="tab:orange", lw=1.0, label=label)
        twin.set_ylabel(label, color="tab:orange")
    ax.legend(handles=handles, loc="best", fontsize="small")
    if abs(alpha[-1] - 1.0) < 1e-8:
        reached = "reaches α = 1"
    else:
        reached = f"ends at α = {alpha[-1]:.3g}"
    shape = f"α turns back {num_turns} times" if num_turns else "α monotone"
    ax.set_title(title or f"Homotopy zero curve ({count} points, {reached}, {shape})")

    for k, (letter, group, (lo, hi)) in enumerate(zip(letters, stretches, windows)):
        panel = fig.add_subplot(grid[1, k])
        # Drawn a little past the frame, so that the curve leaves the panel where it goes on.
        around = slice(max(lo - 1, 0), min(hi + 1, count - 1) + 1)
        panel.plot(s[around], alpha[around], ".-", color="tab:blue", lw=1.2, ms=3)
        ds, band = s[hi] - s[lo], alpha[lo : hi + 1]
        da = max(np.ptp(band), 1e-12)
        panel.set_xlim(s[lo] - 0.05 * ds, s[hi] + 0.05 * ds)
        panel.set_ylim(band.min() - 0.15 * da, band.max() + 0.15 * da)
        panel.plot(s[group], alpha[group], "o", mfc="none", mec="tab:red", ms=6)
        panel.set_title(
            f"{letter}: {group.size} turning point{'s' * (group.size > 1)}", fontsize="small"
        )
        panel.set_xlabel("arc length s")
        if k == 0:
            panel.set_ylabel("α")
        panel.grid(True, alpha=0.3)
        panel.ticklabel_format(axis="y", useOffset=False)
    return fig


def solution_histogram(report, field: str = "t_f", ax: Axes | None = None, *, bins=30) -> Figure:
    """Where the anchors' curves led: each verified path's final time or cost, as a histogram.

    Only paths that reached a verified solution are counted (each contributes the value of
    the solution it reached); the title says how many of all anchors that was. The lowest
    cost solution is marked.

    **Arguments:**

    - `report`: a [`dockhomotopy.SolveReport`][].
    - `field`: "t_f" (final time) or "cost", as the output schema names them ("tf", the
        name before the schema, is read as "t_f").
    - `ax`: draw into this axes; default a new figure.
    - `bins`: as for `matplotlib.axes.Axes.hist`.

    **Returns:**

    The Matplotlib `Figure`.
    """
    field = {"tf": "t_f"}.get(field, field)
    attribute = {"t_f": "t_f", "cost": "cost"}.get(field)
    if attribute is None:
        raise ValueError(f"solution_histogram: field must be 't_f' or 'cost', got {field!r}")
    values = np.concatenate(
        [np.full(s.count, getattr(s, attribute)) for s in report.solutions] or [np.zeros(0)]
    )
    label = {"t_f": _TF_LABEL, "cost": _COST_LABEL}[field]
    fig, ax = _axes(ax, (6.5, 4.0))
    if values.size:
        # Roots are discrete values: centre the bins on the data, even when all agree.
        centre = 0.5 * (values.max() + values.min())
        half = max(0.5 * np.ptp(values) * 1.05, 0.02 * max(abs(centre), 1e-3))
        ax.hist(
            values,
            bins=bins,
            range=(centre - half, centre + half),
            color="tab:blue",
            alpha=0.8,
            label="paths reaching it",
        )
        best = getattr(report.best, attribute)
        ax.axvline(best, color="tab:red", ls="--", lw=1.2, label=f"lowest cost: {best:.4g}")
        ax.legend(loc="best", fontsize="small")
    else:
        ax.text(
            0.5,
            0.5,
            "no anchor reached a solution",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    ax.set_xlabel(label)
    ax.set_ylabel("anchors (paths reaching it)")
    ax.grid(True, alpha=0.3)
    ax.set_title(
        f"{report.reached}/{report.anchors} anchors reached a solution; "
        f"{len(report.solutions)} distinct"
    )
    return fig


def _final_time(row: dict) -> float:
    # Rows name the final time "t_f" or, as written before the shared schema, "tf".
    return row["t_f"] if "t_f" in row else row["tf"]


def sweep_plot(table, ax: Axes | None = None, *, xlabel: str | None = None) -> Figure:
    """t_f and cost of the lowest-cost solution against the swept parameter.

    t_f is on the left axis (solid), the cost on the right (dashed); the t_f of the other
    solutions found at each value are grey dots.

    **Arguments:**

    - `table`: a [`dockhomotopy.SweepTable`][].
    - `ax`: draw into this axes; default a new figure.
    - `xlabel`: the label of the parameter's axis; default the parameter's name with its
        unit for the package's own parameters (`"beta_deg"`: "target orientation β [deg]"),
        else the name as it is.

    **Returns:**

    The Matplotlib `Figure`.
    """
    parameter = table.parameter
    xlabel = xlabel or _PARAMETER_LABELS.get(parameter, parameter)
    best = table.best()
    fig, ax = _axes(ax, (7.0, 4.5))
    ax.set_xlabel(xlabel)
    if not best:
        ax.text(
            0.5, 0.5, "no solutions in the sweep", ha="center", va="center", transform=ax.transAxes
        )
        return fig
    others = [r for r in table.rows if r["rank"] != 0]
    if others:
        ax.plot(
            [r[parameter] for r in others],
            [_final_time(r) for r in others],
            ".",
            color="0.6",
            ms=4,
            label="$t_f$, other solutions",
        )
    x = np.asarray([r[parameter] for r in best])
    lines = ax.plot(
        x, [_final_time(r) for r in best], "-o", color="tab:blue", ms=4, label="$t_f$, lowest cost"
    )
    ax.set_ylabel(_TF_LABEL, color="tab:blue")
    ax.grid(True, alpha=0.3)
    twin = ax.twinx()
    lines += twin.plot(
        x, [r["cost"] for r in best], "--s", color="tab:orange", ms=4, label="cost, lowest cost"
    )
    twin.set_ylabel(_COST_LABEL, color="tab:orange")
    if others:
        lines = ax.get_lines()[:1] + lines
    ax.legend(handles=lines, loc="best", fontsize="small")
    ax.set_title(f"Lowest-cost solution against {xlabel.split(' [')[0]}")
    return fig


_WRITERS = {".gif": "pillow", ".mp4": "ffmpeg"}


def check_animation_path(path, what: str = "animate") -> str:
    """Checks, before any work, that `animate` can write `path`.

    **Arguments:**

    - `path`: the file, ending in `.gif` or `.mp4`.
    - `what`: how an error names the caller (e.g. a command-line flag).

    **Returns:**

    The Matplotlib writer `animate` will use ("pillow" or "ffmpeg"). Raises a one-line
    `ValueError` for another suffix, an `.mp4` without ffmpeg on the PATH, or a path that
    cannot be written.
    """
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise ValueError(f"{what}: {path} must end in .gif or .mp4")
    if writer == "ffmpeg" and not animation.writers.is_available("ffmpeg"):
        raise ValueError(f"{what}: {path}: an MP4 needs ffmpeg on the PATH; write a .gif instead")
    check_writable(path, what)
    return writer


def animate(
    problem,
    w,
    args,
    path,
    *,
    frames: int = 60,
    fps: int = 15,
    dpi: int = 80,
    samples: int = 201,
    title: str | None = None,
) -> Path:
    """Writes an animation of the arm and the target over t in [0, t_f] to `path`: a GIF
    (Matplotlib's Pillow writer) or, when ffmpeg is installed, an MP4.

    Each frame draws the arm (links and base) at time t, the target at t as a docking port
    turned to its orientation (as in `robot_snapshots`), and the paths of the end-effector,
    the target and the base, faint in full and solid up to t. Frames are evenly spaced in
    time, the first at t = 0 and the last at t_f; the motion is sampled at `samples` times
    and linearly interpolated between them.

    **Arguments:**

    - `problem`, `w`, `args`: as for `robot_snapshots`.
    - `path`: the file to write, ending in `.gif` or `.mp4`. Written whole or not at all
        (to a temporary file renamed into place).
    - `frames`: how many frames (at least 2).
    - `fps`: frames per second of the file.
    - `dpi`: resolution; a frame is 5.5 x 5 inches, so 440 x 400 pixels at the default.
    - `samples`: time samples of the motion.
    - `title`: the title above the clock; default "Docking, final time = ... s".

    **Returns:**

    `path` as a `pathlib.Path`.

    Raises a one-line `ValueError` before any work for a path that is neither `.gif` nor
    `.mp4`, an `.mp4` without ffmpeg, a path that cannot be written, or bad counts.
    """
    path = Path(path)
    writer = check_animation_path(path)
    for name, value, least in (("frames", frames, 2), ("fps", fps, 1), ("dpi", dpi, 1)):
        if int(value) != value or value < least:
            raise ValueError(f"animate: {name} must be an integer >= {least}, got {value}")
    if samples < 2:
        raise ValueError(f"animate: samples must be at least 2, got {samples}")
    check_writable(path, "animate")
    motion = _Motion(problem, w, args, samples, "animate")
    times = np.linspace(0.0, motion.t_f, frames)
    q, target = motion.at(times)
    joints = np.asarray(problem.robot.joint_positions(jnp.asarray(q), args))
    oriented = target.shape[1] >= 3
    span = motion.span
    base = motion.base

    fig = Figure(figsize=(5.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(base[:, 0], base[:, 1], "-.", color="tab:green", lw=0.8, alpha=0.35)
    ax.plot(motion.r[:, 0], motion.r[:, 1], "--", color="0.3", lw=0.8, alpha=0.35)
    ax.plot(motion.target[:, 0], motion.target[:, 1], "-", color="tab:red", lw=1.2, alpha=0.35)
    (trail,) = ax.plot([], [], "--", color="0.3", lw=1.2, label="end-effector path")
    (target_trail,) = ax.plot([], [], "-", color="tab:red", lw=2.0, label="target path")
    (base_trail,) = ax.plot([], [], "-.", color="tab:green", lw=1.2, label="base path")
    (arm,) = ax.plot([], [], "-o", color="tab:blue", lw=2.5, ms=4, label="arm", zorder=3)
    (body,) = ax.plot([], [], "s", color="tab:blue", ms=10, zorder=3)
    size = 0.055 * span
    port = Polygon(
        _port_outline(target[0], target[0, 2] if oriented else 0.0, size),
        closed=True,
        fc="mistyrose",
        ec="tab:red",
        lw=1.2,
        zorder=4,
        visible=oriented,
    )
    ax.add_patch(port)
    (dot,) = ax.plot([], [], "o", color="tab:red", ms=6, zorder=4, visible=not oriented)
    points = [joints.reshape(-1, 2), motion.target[:, :2], base]
    if oriented:
        points += [_port_outline(x, x[2], size) for x in target]
    ax.update_datalim(np.concatenate(points))
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize="x-small", framealpha=0.85)
    heading = title or f"Docking, final time = {motion.t_f:.3f} s"
    ax.set_title(f"{heading}\nt = {0.0:.3f} s")
    # Lay out once: a layout rerun per frame would shift the axes as the clock's text changes.
    fig.draw_without_rendering()
    fig.set_layout_engine("none")

    def draw(k: int):
        done = motion.ts <= times[k] + 1e-12 * motion.t_f
        trail.set_data(motion.r[done, 0], motion.r[done, 1])
        target_trail.set_data(motion.target[done, 0], motion.target[done, 1])
        base_trail.set_data(base[done, 0], base[done, 1])
        arm.set_data(joints[k, :, 0], joints[k, :, 1])
        body.set_data(joints[k, :1, 0], joints[k, :1, 1])
        if oriented:
            port.set_xy(_port_outline(target[k], target[k, 2], size))
        else:
            dot.set_data(target[k, :1], target[k, 1:2])
        ax.set_title(f"{heading}\nt = {times[k]:.3f} s")
        return ()

    movie = animation.FuncAnimation(fig, draw, frames=frames, blit=False, repeat=False)
    with tempfile.TemporaryDirectory(prefix="dockhomotopy-animate-") as scratch:
        # Writers want a file name; the finished file is then published atomically.
        rendered = Path(scratch) / f"animation{path.suffix.lower()}"
        if writer == "pillow":
            movie.save(rendered, writer=animation.PillowWriter(fps=fps), dpi=dpi)
        else:
            movie.save(rendered, writer=animation.FFMpegWriter(fps=fps), dpi=dpi)
        data = rendered.read_bytes()
    write_bytes(path, lambda f: f.write(data))
    return path
