"""The paper's three examples (Section 4), a weighted variant, orbital targets and a
free-floating base, as (problem, args)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PyTree

from ._ocp import DockingProblem, SoftDockingProblem, SpeedAccelerationMix, WeightedSpeed
from ._orbital import (
    ClohessyWiltshireTarget,
    ODETarget,
    PoseTarget,
    TumblingTarget,
    relative_motion_field,
)
from ._robots import FreeFloatingManipulator, PlanarManipulator
from ._targets import LinearTarget


def _f64(x) -> jax.Array:
    # Host numbers are put on the device as they are: `jnp.asarray(x, float64)` would run
    # a conversion, a program to fetch in a fresh process. Traced values keep jax.numpy.
    if isinstance(x, jax.core.Tracer):
        return jnp.asarray(x, dtype=jnp.float64)
    return jax.device_put(np.asarray(x, dtype=np.float64))


def _args(r0, v) -> PyTree:
    return {
        "r0": _f64(r0),
        "v": _f64(v),
        "link_lengths": _f64([10.0, 10.0, 2.0]),
        "C0": _f64(np.zeros(5)),
    }


def example1_args(beta_deg=45.0) -> PyTree:
    """The parameters of Example 1: target (10t, 10 + 10t, β) (eq. 31), L = (10, 10, 2), C₀ = 0."""
    xp = jnp if isinstance(beta_deg, jax.core.Tracer) else np  # traced: under vmap or jit
    beta = xp.deg2rad(xp.asarray(beta_deg, dtype=xp.float64))
    return _args(xp.stack([0.0, 10.0, beta]), [10.0, 10.0, 0.0])


def example1(beta_deg: float = 45.0, lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 1: Problem 1, pose match with the target of eq. 31 (n = 5, m = 3, 9 unknowns).

    **Arguments:**

    - `beta_deg`: the target orientation β in degrees (an array gives a batch of `args`).
    - `lagrangian`: the running cost; default φ = q̇ᵀq̇ (eq. 30).

    **Returns:**

    `(problem, args)`. β enters only `args["r0"][2]`, so one compiled residual serves a
    whole β sweep. (The paper counts 2n + m + 1 = 14 unknowns: C₀ is known here.)
    """
    problem = DockingProblem(PlanarManipulator(3), LinearTarget(), lagrangian, kind=1)
    return problem, example1_args(beta_deg)


def example2_args() -> PyTree:
    """The parameters of Examples 2 and 3: target (10t, 10 + 10t, t) (eq. 32)."""
    return _args([0.0, 10.0, 0.0], [10.0, 10.0, 1.0])


def example2(independent: bool = True, lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 2: Problem 2, pose and velocity match with the target of eq. 32.

    The paper counts n = 5, m = 3, n + 1 = 2m and calls the case trivial. But with
    straight-line extremals q̇_f = (q_f − C₀)/t_f, and H_ψ = θ₃/t_f − 1 = 0 is the same
    condition as F_ψ = θ₃ − t_f = 0: the six conditions have rank 5 and the "square"
    system has a curve of solutions (see [`dockhomotopy.terminal_rank`][]). With
    `independent=True` (the default) the dependent ψ-velocity condition is dropped,
    leaving a nontrivial Problem 2 with 5 conditions and 11 unknowns in which the
    transversality condition picks the optimum.

    **Arguments:**

    - `independent`: drop the dependent condition (default), or keep all six.
    - `lagrangian`: the running cost; default φ = q̇ᵀq̇.

    **Returns:**

    `(problem, args)`.
    """
    match_velocity = (0, 1) if independent else (0, 1, 2)
    problem = DockingProblem(
        PlanarManipulator(3),
        LinearTarget(),
        lagrangian,
        kind=2,
        match=(0, 1, 2),
        match_velocity=match_velocity,
    )
    return problem, example2_args()


def example3(lagrangian=None) -> tuple[DockingProblem, PyTree]:
    """Example 3: Problem 2, position and velocity match only (m = 2), 10 unknowns.

    **Arguments:**

    - `lagrangian`: the running cost; default φ = q̇ᵀq̇.

    **Returns:**

    `(problem, args)` for the target of eq. 32.
    """
    problem = DockingProblem(PlanarManipulator(3), LinearTarget(), lagrangian, kind=2, match=(0, 1))
    return problem, example2_args()


def weighted_example(kind: int = 2) -> tuple[DockingProblem, PyTree]:
    """Example 3's docking (position and velocity, m = 2) with φ = q̇ᵀM(q)q̇.

    M(q) = I + diag(0, 0, cos²θ₁, cos²θ₂, cos²θ₃) ([`dockhomotopy.link_cosine_mass`][]):
    the extremals curve, the flow map and its sensitivities are computed numerically.

    **Arguments:**

    - `kind`: 2 (default, soft docking with position and velocity) or 1 (position only).

    **Returns:**

    `(problem, args)` for the target of eq. 32.
    """
    problem = DockingProblem(
        PlanarManipulator(3), LinearTarget(), WeightedSpeed(), kind=kind, match=(0, 1)
    )
    return problem, example2_args()


EARTH_MU = 3.986004418e14
"""The Earth's gravitational parameter μ (m³/s², EGM96)."""

LEO_RADIUS = 6378137.0 + 400e3
"""The radius of the orbital examples' circular reference orbit: 400 km altitude (m)."""

LEO_MEAN_MOTION = math.sqrt(EARTH_MU / LEO_RADIUS**3)
"""Its mean motion n = √(μ/a³) ≈ 1.131e-3 rad/s (a period of 92.6 minutes)."""

ORBITAL_STATE = (6.0, 14.0, 0.02, -0.08)
"""The orbital examples' target state at t = 0 in Hill's frame: (x, y, ẋ, ẏ) =
(6 m radial, 14 m along-track, 0.02 m/s, −0.08 m/s)."""


def _check_orbital(omega, psi0, mean_motion, relative_state):
    for name, value in (("omega", omega), ("psi0", psi0), ("mean_motion", mean_motion)):
        if np.shape(value) != () or not np.isfinite(value):
            raise ValueError(f"orbital example: {name} must be a finite number, got {value!r}")
    if not mean_motion > 0:
        raise ValueError(f"orbital example: mean_motion must be > 0 (rad/s), got {mean_motion!r}")
    state = np.asarray(relative_state, dtype=np.float64)
    if state.shape != (4,) or not np.all(np.isfinite(state)):
        raise ValueError(
            "orbital example: relative_state must be 4 finite numbers (x, y, xdot, ydot), "
            f"got {relative_state!r}"
        )
    return state


def orbital_args(
    omega: float = 0.05,
    psi0: float = 1.0,
    *,
    mean_motion: float = LEO_MEAN_MOTION,
    relative_state=ORBITAL_STATE,
) -> PyTree:
    """The parameters of the orbital examples: a target drifting in Hill's frame of a
    400 km circular orbit and tumbling at ω, the paper's arm (L = (10, 10, 2) m, C₀ = 0).

    The frame is Hill's: x radial (away from the Earth), y along-track, the arm's base at
    its origin. At t = 0 the target is at (6, 14) m, moving at (0.02, −0.08) m/s, its
    orientation ψ₀ = 1 rad. Over the docking's tens of seconds it stays within 20 m of the
    base; orbital mechanics bends its path away from the straight line by 0.13 m in 40 s,
    and over an orbit it drifts along-track by −(6n x₀ + 3ẏ₀) ≈ 0.2 m/s on average.

    **Arguments:**

    - `omega`: the tumble rate ω (rad/s) in Hill's frame; a scalar.
    - `psi0`: the target orientation at t = 0 (rad).
    - `mean_motion`: n (rad/s), > 0; default that of a 400 km orbit, 1.131e-3 rad/s.
    - `relative_state`: (x₀, y₀, ẋ₀, ẏ₀) (m, m/s); default `ORBITAL_STATE`.

    **Returns:**

    A dict of float64 arrays: `mean_motion`, `relative_state` (4,), `psi0`, `omega`,
    `orbit_radius` (a = (μ/n²)^(1/3), for [`dockhomotopy.relative_motion_field`][]),
    `link_lengths` (3,), `C0` (5,). ω and ψ₀ are array leaves, so one compiled solver
    serves a sweep over either.

    Raises a one-line `ValueError` for n ≤ 0, non-finite numbers or a state not of 4.
    """
    state = _check_orbital(omega, psi0, mean_motion, relative_state)
    return {
        "mean_motion": jnp.asarray(mean_motion, dtype=jnp.float64),
        "orbit_radius": jnp.asarray((EARTH_MU / mean_motion**2) ** (1.0 / 3.0), jnp.float64),
        "relative_state": jnp.asarray(state),
        "psi0": jnp.asarray(psi0, dtype=jnp.float64),
        "omega": jnp.asarray(omega, dtype=jnp.float64),
        "link_lengths": jnp.array([10.0, 10.0, 2.0]),
        "C0": jnp.zeros(5),
    }


def orbital_example(omega: float = 0.05, **kwargs) -> tuple[DockingProblem, PyTree]:
    """A target in Clohessy–Wiltshire relative motion, tumbling: Problem 1, pose match.

    The target's position is [`dockhomotopy.ClohessyWiltshireTarget`][] in closed form,
    its orientation [`dockhomotopy.TumblingTarget`][] ψ_t = ψ₀ + ω t; the paper's arm
    (n = 5, m = 3, 9 unknowns) must match (x, y, ψ) at a free t_f with φ = q̇ᵀq̇. The
    tumble makes t_f finite: waiting costs the gripper a turn of ω per second.

    **Arguments:**

    - `omega`: the tumble rate ω (rad/s).
    - `kwargs`: the other parameters of [`dockhomotopy.orbital_args`][].

    **Returns:**

    `(problem, args)`.
    """
    target = PoseTarget(ClohessyWiltshireTarget(), TumblingTarget())
    problem = DockingProblem(PlanarManipulator(3), target, kind=1)
    return problem, orbital_args(omega, **kwargs)


def orbital_ode_example(omega: float = 0.05, **kwargs) -> tuple[DockingProblem, PyTree]:
    """The target of [`dockhomotopy.orbital_example`][] moving under two-body gravity,
    its position integrated by diffrax: Problem 1, pose match.

    The position is an [`dockhomotopy.ODETarget`][] of
    [`dockhomotopy.relative_motion_field`][] (the nonlinear equations that the
    Clohessy–Wiltshire ones linearise) from the same state; the orientation tumbles at ω.
    At these distances (20 m of a 6778 km orbit) the two motions differ by less than a
    micrometre over a minute, so the two examples' roots agree to about that.

    **Arguments:**

    - `omega`: the tumble rate ω (rad/s).
    - `kwargs`: the other parameters of [`dockhomotopy.orbital_args`][].

    **Returns:**

    `(problem, args)`.
    """
    position = ODETarget(relative_motion_field, outputs=(0, 1), initial_key="relative_state")
    target = PoseTarget(position, TumblingTarget())
    problem = DockingProblem(PlanarManipulator(3), target, kind=1)
    return problem, orbital_args(omega, **kwargs)


FREE_FLOATING_MASSES = {
    "base_mass": 2000.0,
    "link_masses": (200.0, 200.0, 40.0),
    "base_inertia": 3000.0,
    "link_inertias": (200.0 * 10.0**2 / 12, 200.0 * 10.0**2 / 12, 40.0 * 2.0**2 / 12),
}
"""The free-floating example's masses (kg) and inertias (kg m², about each body's centre of
mass). The paper states none: these are our choice, of a servicing spacecraft's order (a
2 t base; 10 m links of 200 kg, as the 17 m, 1.8 t SSRMS; a 40 kg wrist and gripper). The
inertias are uniform rods' mL²/12 and a 3 m cube's m(a² + b²)/12."""


def free_floating_args(
    beta_deg=45.0,
    *,
    base_mass: float = FREE_FLOATING_MASSES["base_mass"],
    link_masses=FREE_FLOATING_MASSES["link_masses"],
    link_lengths=(10.0, 10.0, 2.0),
) -> PyTree:
    """The parameters of the free-floating example: Example 1's target (10t, 10 + 10t, β)
    and arm (L = (10, 10, 2) m, C₀ = 0, the base at the origin at t = 0), with masses.

    **Arguments:**

    - `beta_deg`: the target orientation β in degrees.
    - `base_mass`: m₀ (kg), > 0; default 2000.
    - `link_masses`: (m₁, …, m_k) (kg), each > 0; default (200, 200, 40).
    - `link_lengths`: (L₁, …, L_k) (m), each > 0; default the paper's (10, 10, 2).

    **Returns:**

    A dict of float64 arrays: `r0` (3,), `v` (3,) (the target), `link_lengths` (k,),
    `link_masses` (k,), `base_mass` (), `base_position` (2,) = 0, `C0` (k,) = 0,
    `link_inertias` (k,) (uniform rods, mᵢLᵢ²/12) and `base_inertia` () (a 3 m cube,
    1.5 m₀ m²); for the defaults these are `FREE_FLOATING_MASSES`.

    Raises a one-line `ValueError` for a length or mass ≤ 0 or not finite, or lengths and
    masses of different counts.
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    masses = np.asarray(link_masses, dtype=np.float64)
    base = np.asarray(base_mass, dtype=np.float64)
    if lengths.ndim != 1 or lengths.size == 0 or masses.shape != lengths.shape:
        raise ValueError(
            "free-floating example: link_lengths and link_masses must be two lists of the "
            f"same length, got shapes {lengths.shape} and {masses.shape}"
        )
    for name, value in (("link_lengths", lengths), ("link_masses", masses), ("base_mass", base)):
        if not np.all(np.isfinite(value)) or not np.all(value > 0):
            raise ValueError(
                f"free-floating example: {name} must be finite and > 0, got {value.tolist()}"
            )
    if base.shape != ():
        raise ValueError(f"free-floating example: base_mass must be a number, got {base_mass!r}")
    beta = jnp.deg2rad(jnp.asarray(beta_deg, dtype=jnp.float64))
    k = lengths.size
    return {
        "r0": jnp.stack([jnp.zeros_like(beta), jnp.full_like(beta, 10.0), beta], axis=-1),
        "v": jnp.array([10.0, 10.0, 0.0]),
        "link_lengths": jnp.asarray(lengths),
        "link_masses": jnp.asarray(masses),
        "base_mass": jnp.asarray(base),
        "base_position": jnp.zeros(2),
        "C0": jnp.zeros(k),
        "link_inertias": jnp.asarray(masses * lengths**2 / 12),
        "base_inertia": jnp.asarray(1.5 * base),
    }


def free_floating_example(
    beta_deg: float = 45.0, lagrangian=None, **kwargs
) -> tuple[DockingProblem, PyTree]:
    """Example 1 with a free-floating base: Problem 1, pose match, the base's position the
    reaction to the joints ([`dockhomotopy.FreeFloatingManipulator`][]).

    The coordinates are the three link angles (n = 3, m = 3: 7 unknowns q̇(0), d, t_f);
    φ = θ̇ᵀθ̇ (the joints' part of Example 1's cost: the base is not driven, so its motion
    costs nothing). The centre of mass stays where it is at t = 0, and the arm reaches as
    far as the shorter virtual links ℓ = L − w allow.

    **Arguments:**

    - `beta_deg`: the target orientation β in degrees.
    - `lagrangian`: the running cost; default φ = q̇ᵀq̇ on the link angles.
    - `kwargs`: the masses and lengths of [`dockhomotopy.free_floating_args`][].

    **Returns:**

    `(problem, args)`.
    """
    args = free_floating_args(beta_deg, **kwargs)
    robot = FreeFloatingManipulator(int(args["link_lengths"].shape[0]))
    robot.check_args(args)
    problem = DockingProblem(robot, LinearTarget(), lagrangian, kind=1)
    return problem, args


SOFT_EXAMPLES = {1: "example1", 2: "example2", 3: "example3"}
"""The paper's examples whose robot, target and matched components `soft_docking_example`
reuses."""


def soft_docking_example(
    c: float = 1.0, problem: int = 2, example: int = 2
) -> tuple[SoftDockingProblem, PyTree]:
    """Soft docking with accelerations, φ = q̇ᵀq̇ + c q̈ᵀq̈, on a paper's robot and target.

    The robot starts at rest at C₀ = 0 (q̇(0) = 0). `example` picks the paper's target and
    matched components: 1, the target of eq. 31 (β = 45°) and its pose (x, y, ψ); 2, the
    target of eq. 32 and its pose; 3, that target's position (x, y). Problem 2 also matches
    the same components of the velocity (for Example 2 all six conditions, independent
    here: q̇_f is free of q_f). The unknowns are w = (q̈(0), q⃛(0), d, [e,] t_f): 14 for
    Problem 1 of Examples 1 and 2, 17 for Problem 2 of Example 2, 15 for Example 3's.

    **Arguments:**

    - `c`: the acceleration weight c₂ = c (s², > 0 and finite; c₁ = 1).
    - `problem`: 1 (pose) or 2 (pose and velocity).
    - `example`: 1, 2 or 3, as above.

    **Returns:**

    `(problem, args)`: a [`dockhomotopy.SoftDockingProblem`][] and the example's `args`
    (those of [`dockhomotopy.example1_args`][] or [`dockhomotopy.example2_args`][]).

    Raises a one-line `ValueError` for a `c` that is not a finite number > 0, or a
    `problem` or `example` out of range.
    """
    if isinstance(c, bool) or np.shape(c) != () or not np.isfinite(c) or not c > 0:
        raise ValueError(f"soft_docking_example: c must be a finite number > 0, got {c!r}")
    if problem not in (1, 2):
        raise ValueError(f"soft_docking_example: problem must be 1 or 2, got {problem!r}")
    if example not in SOFT_EXAMPLES:
        raise ValueError(f"soft_docking_example: example must be 1, 2 or 3, got {example!r}")
    match = (0, 1) if example == 3 else (0, 1, 2)
    args = example1_args() if example == 1 else example2_args()
    lagrangian = SpeedAccelerationMix(1.0, float(c))
    soft = SoftDockingProblem(
        PlanarManipulator(3), LinearTarget(), lagrangian, kind=problem, match=match
    )
    return soft, args
