"""dockhomotopy: optimal trajectories for a space robot docking with a moving target,
found by probability-one homotopy curve tracking in JAX.

!!! warning "Importing dockhomotopy switches on float64 for the whole process"

    `import dockhomotopy` calls `jax.config.update("jax_enable_x64", True)`: from then on
    JAX's default float is float64 in every library of the process, not only here. Neither
    optimistix nor diffrax changes global configuration on import; this package does, for a
    reason. A solution is a claim checked by a fresh evaluation of its residual to 1e-10
    (`solve`'s `residual_tol`), and the tracker's tolerances go down to 1e-10; float32
    (resolution 1.2e-7) cannot reach either, so a float32 run could verify nothing. The
    switch cannot wait for the first `solve` either: arrays made before it (anchors,
    `args`) would stay float32. So it is made once, at import, and this is the rule:

    - arrays created before the import keep their dtype; new default floats are float64;
    - code that must run in float32 should run dockhomotopy in a process of its own (or
      pass explicit `dtype=jnp.float32` to its own arrays);
    - the command line (`dockhomotopy ...`) runs in float64 by the same import.
"""

import jax as _jax

# The rule of the module docstring: every answer is checked to 1e-10, so float64 is on.
_jax.config.update("jax_enable_x64", True)

# The homotopy tracker (problem-agnostic).
# Experiments: many anchors, sweeps, analysis of what was found.
from ._analysis import Solution as Solution
from ._analysis import alpha_turning_points as alpha_turning_points
from ._analysis import alpha_turns as alpha_turns
from ._cache import use_compile_cache as use_compile_cache
from ._distributed import ProcessPool as ProcessPool
from ._distributed import dask_client as dask_client
from ._examples import example1 as example1
from ._examples import example1_args as example1_args
from ._examples import example2 as example2
from ._examples import example2_args as example2_args
from ._examples import example3 as example3
from ._examples import free_floating_args as free_floating_args
from ._examples import free_floating_example as free_floating_example
from ._examples import orbital_args as orbital_args
from ._examples import orbital_example as orbital_example
from ._examples import orbital_ode_example as orbital_ode_example
from ._examples import soft_docking_example as soft_docking_example
from ._examples import weighted_example as weighted_example
from ._files import check_writable as check_writable
from ._files import json_text as json_text
from ._files import write_bytes as write_bytes
from ._files import write_text as write_text
from ._homotopy._batch import track_batch as track_batch
from ._homotopy._endgame import Landing as Landing
from ._homotopy._endgame import polish as polish
from ._homotopy._interpolation import CurvePoint as CurvePoint
from ._homotopy._iterate import AbstractTracker as AbstractTracker
from ._homotopy._linalg import LU as LU
from ._homotopy._linalg import QR as QR
from ._homotopy._linalg import AbstractLinearSolver as AbstractLinearSolver
from ._homotopy._linalg import AutoLinearSolver as AutoLinearSolver
from ._homotopy._linalg import GaussJordan as GaussJordan
from ._homotopy._maps import AbstractHomotopy as AbstractHomotopy
from ._homotopy._maps import CustomHomotopy as CustomHomotopy
from ._homotopy._maps import FixedPointHomotopy as FixedPointHomotopy
from ._homotopy._normal_flow import NormalFlow as NormalFlow
from ._homotopy._normal_flow import NormalFlowState as NormalFlowState
from ._homotopy._region import BoundedHomotopy as BoundedHomotopy
from ._homotopy._region import Region as Region
from ._homotopy._results import RESULTS as RESULTS
from ._homotopy._results import Curve as Curve
from ._homotopy._results import TrackResult as TrackResult
from ._homotopy._results import count_results as count_results
from ._homotopy._results import from_optimistix as from_optimistix
from ._homotopy._results import to_optimistix as to_optimistix
from ._homotopy._track import track as track
from ._homotopy._workers import close_workers as close_workers

# The optimal-control formulation (the paper's Section 2) and the paper's robot and targets.
from ._ocp import AbstractAccelerationLagrangian as AbstractAccelerationLagrangian
from ._ocp import AbstractLagrangian as AbstractLagrangian
from ._ocp import AccelerationNorm as AccelerationNorm
from ._ocp import Bounds as Bounds
from ._ocp import DockingProblem as DockingProblem
from ._ocp import Endpoint as Endpoint
from ._ocp import EulerLagrange as EulerLagrange
from ._ocp import EulerPoisson as EulerPoisson
from ._ocp import FunctionAccelerationLagrangian as FunctionAccelerationLagrangian
from ._ocp import FunctionLagrangian as FunctionLagrangian
from ._ocp import PoissonState as PoissonState
from ._ocp import Scaling as Scaling
from ._ocp import Shooting as Shooting
from ._ocp import SoftDockingProblem as SoftDockingProblem
from ._ocp import SoftUnknowns as SoftUnknowns
from ._ocp import SpeedAccelerationMix as SpeedAccelerationMix
from ._ocp import SquaredSpeed as SquaredSpeed
from ._ocp import TerminalRank as TerminalRank
from ._ocp import Trajectory as Trajectory
from ._ocp import TrivialDockingProblem as TrivialDockingProblem
from ._ocp import Unknowns as Unknowns
from ._ocp import WeightedSpeed as WeightedSpeed
from ._ocp import characteristic_scales as characteristic_scales
from ._ocp import independent_problem as independent_problem
from ._ocp import link_cosine_mass as link_cosine_mass
from ._ocp import terminal_rank as terminal_rank
from ._orbital import ClohessyWiltshireTarget as ClohessyWiltshireTarget
from ._orbital import ODETarget as ODETarget
from ._orbital import PoseTarget as PoseTarget
from ._orbital import TumblingTarget as TumblingTarget
from ._orbital import relative_motion_field as relative_motion_field
from ._problem import AbstractProblem as AbstractProblem
from ._reproduce import ReproducedCase as ReproducedCase
from ._reproduce import ReproduceReport as ReproduceReport
from ._reproduce import check_solve_fits as check_solve_fits
from ._reproduce import reproduce as reproduce
from ._reproduce import timed_solve as timed_solve
from ._robots import AbstractRobot as AbstractRobot
from ._robots import FreeFloatingManipulator as FreeFloatingManipulator
from ._robots import PlanarManipulator as PlanarManipulator
from ._solve import BOUNDED_OPTIONS as BOUNDED_OPTIONS
from ._solve import SolveReport as SolveReport
from ._solve import draw_anchors as draw_anchors
from ._solve import solve as solve
from ._solve import solve_anchors as solve_anchors
from ._sweep import SweepTable as SweepTable
from ._sweep import sweep as sweep
from ._targets import AbstractTarget as AbstractTarget
from ._targets import FunctionTarget as FunctionTarget
from ._targets import LinearTarget as LinearTarget
from ._version import __version__ as __version__


def __getattr__(name):
    # `dh.plot` without importing matplotlib when the package is imported: it is an extra.
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
