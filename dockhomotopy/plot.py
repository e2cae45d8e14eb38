"""Figures of what the package computes: the arm's motion against the target's (the paper's
Figures 3-6), a homotopy zero curve (Figure 7), where the anchors' curves led, and sweeps.

Every function draws with Matplotlib's object API and returns the `Figure`; none calls
`pyplot.show()`, so they work under any backend, including none (save with
`fig.savefig(path)`). Pass `ax` to draw into an existing axes instead of a new figure.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

try:
    import matplotlib
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
except ImportError as e:
    raise ImportError(
        "dockhomotopy.plot needs matplotlib, which is not installed: "
        "pip install 'dockhomotopy[plot]'"
    ) from e

__all__ = ["robot_snapshots", "zero_curve", "solution_histogram", "sweep_plot"]


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax
    # A bare Figure (not pyplot's) owns no GUI window and is freed with its last reference.
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


@eqx.filter_jit
def _motion(problem, w, args, ts):
    traj = problem.trajectory(w, args, ts)
    target = jax.vmap(lambda t: problem.target(t, args))(ts)
    return traj, target


def robot_snapshots(
    problem,
    w,
    args,
    num: int = 8,
    ax: Axes | None = None,
    *,
    samples: int = 201,
    title: str | None = None,
) -> Figure:
    """The arm at `num` instants of the motion that `w` shoots, with the end-effector's path
    and the target's path r_t(t), t in [0, t_f] (the paper's Figures 3-6).

    Each snapshot draws the base (a square) and the links (lines through the joints),
    shaded from light (t = 0) to dark (t = t_f). The end-effector's path is dashed, the
    target's path red, the docking point r_t(t_f) a star with an arrow along the target's
    orientation there.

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

    **Returns:**

    The Matplotlib `Figure`.
    """
    if num < 2:
        raise ValueError(f"robot_snapshots: num must be at least 2, got {num}")
    w = jnp.asarray(w, jnp.float64)
    t_f = float(problem.split(w).t_f)
    if not (np.isfinite(t_f) and t_f > 0):
        raise ValueError(f"robot_snapshots: w has final time {t_f}; need a finite t_f > 0")
    # Snapshot times are part of the sample grid, so the arm lands exactly on the paths.
    stride = max(1, (samples - 1) // (num - 1))
    samples = stride * (num - 1) + 1
    ts = jnp.linspace(0.0, t_f, samples)
    traj, target = _motion(problem, w, args, ts)
    q, r, target = np.asarray(traj.q), np.asarray(traj.r), np.asarray(target)
    if not np.all(np.isfinite(q)):
        raise ValueError("robot_snapshots: the extremal could not be integrated (non-finite q)")
    snaps = np.arange(0, samples, stride)
    joints = np.asarray(problem.robot.joint_positions(jnp.asarray(q[snaps]), args))

    fig, ax = _axes(ax, (6.5, 6.0))
    colours = matplotlib.colormaps["Blues"](np.linspace(0.35, 1.0, num))
    for k, (pts, colour) in enumerate(zip(joints, colours)):
        label = None
        if k == 0:
            label = "arm at t = 0"
        elif k == num - 1:
            label = f"arm at t_f = {t_f:.3f} s"
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=colour, lw=2.0, ms=3.0, label=label)
        ax.plot(pts[0, 0], pts[0, 1], "s", color=colour, ms=8.0)
    ax.plot(r[:, 0], r[:, 1], "--", color="0.3", lw=1.2, label="end-effector path")
    ax.plot(target[:, 0], target[:, 1], "-", color="tab:red", lw=2.0, label="target path r_t(t)")
    ax.plot(target[0, 0], target[0, 1], "o", color="tab:red", ms=6.0, mfc="white")
    ax.plot(
        target[-1, 0],
        target[-1, 1],
        "*",
        color="tab:red",
        ms=16.0,
        mec="k",
        label="docking point r_t(t_f)",
        zorder=5,
    )
    if target.shape[1] >= 3:
        # The pose's third entry is the target's orientation psi_t: what the gripper matches.
        span = np.ptp(np.concatenate([joints.reshape(-1, 2), target[:, :2]]), axis=0).max()
        psi = target[-1, 2]
        tip = target[-1, :2] + 0.1 * span * np.array([np.cos(psi), np.sin(psi)])
        ax.annotate(
            "",
            xy=tuple(tip),
            xytext=tuple(target[-1, :2]),
            arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=1.5),
            annotation_clip=False,
        )
        ax.plot(
            [],
            [],
            marker=r"$\rightarrow$",
            ls="none",
            color="tab:red",
            ms=10,
            label="target orientation at t_f",
        )
        ax.update_datalim([tip])
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"Optimal robot trajectory, final time = {t_f:.3f} s")
    ax.legend(loc="best", fontsize="small", framealpha=0.85)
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


def zero_curve(
    curve,
    component: int | str | None = None,
    ax: Axes | None = None,
    *,
    names: Sequence[str] | None = None,
    title: str | None = None,
) -> Figure:
    """A homotopy zero curve: alpha against arc length (the paper's Figure 7), and
    optionally one component of w against arc length on a second axis.

    **Arguments:**

    - `curve`: a [`dockhomotopy.Curve`][] from `dh.track(..., options=dh.NormalFlow(record=R))`
        (or the `TrackResult` holding it). One curve, not a batch.
    - `component`: an index into w, or a name from `names`; default none.
    - `ax`: draw into this axes; default a new figure.
    - `names`: labels of the entries of w (e.g. `problem.unknown_names`).
    - `title`: the title; default says how often alpha turned back.

    **Returns:**

    The Matplotlib `Figure`.
    """
    curve = getattr(curve, "curve", curve)
    if curve is None:
        raise ValueError("zero_curve: no recorded curve; track with NormalFlow(record=R), R > 0")
    s, y = np.asarray(curve.s), np.asarray(curve.y)
    if s.ndim != 1:
        raise ValueError(f"zero_curve: expected one curve, got a batch of shape {s.shape[:-1]}")
    count = int(curve.count)
    if count < 2:
        raise ValueError(f"zero_curve: the curve has {count} recorded point(s); need at least 2")
    s, y = s[:count], y[:count]
    alpha = y[:, 0]
    # A turning point in alpha is where continuation in alpha would have had to stop.
    dalpha = np.sign(np.diff(alpha))
    dalpha = dalpha[dalpha != 0]
    turns = int(np.sum(dalpha[1:] != dalpha[:-1]))

    fig, ax = _axes(ax, (7.0, 4.5))
    ax.plot(s, alpha, "-", color="tab:blue", lw=1.5, label="alpha")
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.axhline(0.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("arc length s")
    ax.set_ylabel("alpha", color="tab:blue")
    ax.grid(True, alpha=0.3)
    handles = ax.get_lines()[:1]
    if component is not None:
        j = _component_index(component, names, y.shape[1] - 1)
        label = names[j] if names is not None else f"w[{j}]"
        twin = ax.twinx()
        handles += twin.plot(s, y[:, 1 + j], "-", color="tab:orange", lw=1.0, label=label)
        twin.set_ylabel(label, color="tab:orange")
    ax.legend(handles=handles, loc="best", fontsize="small")
    if abs(alpha[-1] - 1.0) < 1e-8:
        reached = "reaches alpha = 1"
    else:
        reached = f"ends at alpha = {alpha[-1]:.3g}"
    shape = f"alpha turns back {turns} times" if turns else "alpha monotone"
    ax.set_title(title or f"Homotopy zero curve ({count} points, {reached}, {shape})")
    return fig


def solution_histogram(report, field: str = "tf", ax: Axes | None = None, *, bins=30) -> Figure:
    """Where the anchors' curves led: each verified path's final time or cost, as a histogram.

    Only paths that reached a verified solution are counted (each contributes the value of
    the solution it reached); the title says how many of all anchors that was. The lowest
    cost solution is marked.

    **Arguments:**

    - `report`: a [`dockhomotopy.SolveReport`][].
    - `field`: "tf" (final time) or "cost".
    - `ax`: draw into this axes; default a new figure.
    - `bins`: as for `matplotlib.axes.Axes.hist`.

    **Returns:**

    The Matplotlib `Figure`.
    """
    attribute = {"tf": "t_f", "cost": "cost"}.get(field)
    if attribute is None:
        raise ValueError(f"solution_histogram: field must be 'tf' or 'cost', got {field!r}")
    values = np.concatenate(
        [np.full(s.count, getattr(s, attribute)) for s in report.solutions] or [np.zeros(0)]
    )
    label = {"tf": "final time t_f [s]", "cost": "cost"}[field]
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
    ax.set_ylabel("anchors")
    ax.grid(True, alpha=0.3)
    ax.set_title(
        f"{report.reached}/{report.anchors} anchors reached a solution; "
        f"{len(report.solutions)} distinct"
    )
    return fig


def sweep_plot(table, ax: Axes | None = None) -> Figure:
    """t_f and cost of the lowest-cost solution against the swept parameter.

    t_f is on the left axis (solid), the cost on the right (dashed); the t_f of the other
    solutions found at each value are grey dots.

    **Arguments:**

    - `table`: a [`dockhomotopy.SweepTable`][].
    - `ax`: draw into this axes; default a new figure.

    **Returns:**

    The Matplotlib `Figure`.
    """
    parameter = table.parameter
    best = table.best()
    fig, ax = _axes(ax, (7.0, 4.5))
    if not best:
        ax.text(
            0.5, 0.5, "no solutions in the sweep", ha="center", va="center", transform=ax.transAxes
        )
        ax.set_xlabel(parameter)
        return fig
    others = [r for r in table.rows if r["rank"] != 0]
    if others:
        ax.plot(
            [r[parameter] for r in others],
            [r["tf"] for r in others],
            ".",
            color="0.6",
            ms=4,
            label="t_f, other solutions",
        )
    x = np.asarray([r[parameter] for r in best])
    lines = ax.plot(
        x, [r["tf"] for r in best], "-o", color="tab:blue", ms=4, label="t_f, lowest cost"
    )
    ax.set_xlabel(parameter)
    ax.set_ylabel("final time t_f [s]", color="tab:blue")
    ax.grid(True, alpha=0.3)
    twin = ax.twinx()
    lines += twin.plot(
        x, [r["cost"] for r in best], "--s", color="tab:orange", ms=4, label="cost, lowest cost"
    )
    twin.set_ylabel("cost", color="tab:orange")
    if others:
        lines = ax.get_lines()[:1] + lines
    ax.legend(handles=lines, loc="best", fontsize="small")
    ax.set_title(f"Lowest-cost solution against {parameter}")
    return fig
