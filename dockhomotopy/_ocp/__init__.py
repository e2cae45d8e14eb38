"""The paper's Section 2: from φ, f and r_t to the residual F(w). Knows nothing of tracking."""

from ._euler_lagrange import (
    AbstractLagrangian as AbstractLagrangian,
    EulerLagrange as EulerLagrange,
    FunctionLagrangian as FunctionLagrangian,
    link_cosine_mass as link_cosine_mass,
    SquaredSpeed as SquaredSpeed,
    WeightedSpeed as WeightedSpeed,
)
from ._problem import (
    DockingProblem as DockingProblem,
    Endpoint as Endpoint,
    Trajectory as Trajectory,
    Unknowns as Unknowns,
)
from ._shooting import Shooting as Shooting
