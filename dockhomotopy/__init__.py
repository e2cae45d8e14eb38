"""dockhomotopy: optimal trajectories for a space robot docking with a moving target,
found by probability-one homotopy curve tracking in JAX."""

import jax as _jax

# Answers are checked to 1e-10 residuals: the package computes in float64.
_jax.config.update("jax_enable_x64", True)

from ._homotopy._batch import track_batch as track_batch
from ._homotopy._maps import (
    AbstractHomotopy as AbstractHomotopy,
    CustomHomotopy as CustomHomotopy,
    FixedPointHomotopy as FixedPointHomotopy,
)
from ._homotopy._normal_flow import NormalFlow as NormalFlow
from ._homotopy._results import (
    RESULTS as RESULTS,
    Curve as Curve,
    TrackResult as TrackResult,
    count_results as count_results,
)
from ._homotopy._track import track as track

__version__ = "0.1.0"
