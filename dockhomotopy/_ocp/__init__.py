"""The paper's Section 2: from φ, f and r_t to the residual F(w). Knows nothing of tracking."""

from ._bounds import Bounds as Bounds
from ._euler_lagrange import AbstractLagrangian as AbstractLagrangian
from ._euler_lagrange import EulerLagrange as EulerLagrange
from ._euler_lagrange import FunctionLagrangian as FunctionLagrangian
from ._euler_lagrange import SquaredSpeed as SquaredSpeed
from ._euler_lagrange import WeightedSpeed as WeightedSpeed
from ._euler_lagrange import link_cosine_mass as link_cosine_mass
from ._problem import DockingProblem as DockingProblem
from ._problem import Endpoint as Endpoint
from ._problem import Trajectory as Trajectory
from ._problem import Unknowns as Unknowns
from ._rank import TerminalRank as TerminalRank
from ._rank import independent_problem as independent_problem
from ._rank import terminal_rank as terminal_rank
from ._scaling import Scaling as Scaling
from ._scaling import characteristic_scales as characteristic_scales
from ._second_order import reduced_hessian as reduced_hessian
from ._second_order import second_order_kind as second_order_kind
from ._shooting import Shooting as Shooting
from ._trivial import TrivialDockingProblem as TrivialDockingProblem
