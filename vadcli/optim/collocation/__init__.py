"""Direct transcription with CasADi + IPOPT for collocation robots (Cassie), the style network inside.

Three parts, as rockit separates a stage, its transcription method and the solver:

* ``problem``: what the robot supplies (``CollocationRobot``: dynamics, constraints ``g <= 0`` and
  costs over symbolic variables, its sizes from its spec and task vector) and the plain network's
  style cost of a trajectory (``evaluate_style_cost``).
* ``transcription``: ``Transcription`` builds one parametric NLP per (robot parameters, grid size,
  network architecture, built options), with the lifted pooling and the hand-assembled
  Jacobian/Hessian; it packs and unpacks decision vectors and gives their bounds.
* ``solver``: ``IpoptSolver`` runs IPOPT on a transcription (``CollocationOptions``, the status map)
  and returns an honest ``SolveRecord`` for every solve, never a failure passed off as a success.

``plan_collocation`` (``plan``) joins them with an ``NLPCache``: the task (start, goal, cones), alpha,
the target VAD and the network weights are the NLP's *parameters*, so a new query or a retrained
network re-solves the same NLP. Two stages per query:

1. **base** (no style) from the robot's ``initial_guess`` (turn, then walk around the cones);
2. **style**, ``base + alpha * C_style``, from the base solution (primal warm start; IPOPT's
   ``warm_start_init_point`` with a small ``mu_init`` was measured 2-5x slower: the style gradient
   moves the optimum far, and iterates pinned to the old active bounds then crawl).

Exact Hessians; iteration caps only, never CPU-time caps.
"""

from vadcli.optim.collocation.plan import DEFAULT_CACHE, NLPCache, NLPKey, plan_collocation
from vadcli.optim.collocation.problem import CollocationRobot, Dimensions, evaluate_style_cost
from vadcli.optim.collocation.solver import CollocationOptions, IpoptSolver, Solved, Stage
from vadcli.optim.collocation.transcription import Lifting, Transcription

__all__ = [
    "DEFAULT_CACHE",
    "CollocationOptions",
    "CollocationRobot",
    "Dimensions",
    "IpoptSolver",
    "Lifting",
    "NLPCache",
    "NLPKey",
    "Solved",
    "Stage",
    "Transcription",
    "evaluate_style_cost",
    "plan_collocation",
]
