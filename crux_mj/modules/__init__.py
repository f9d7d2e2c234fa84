"""The paper's four modules as parts (Section 2.2, Eqs. 4-12): each one interface, its implementations beside it,
the ideal one included.

========================  ===============================  ==========================================
module (file)             interface                        parts (the ideal one last)
========================  ===============================  ==========================================
goal (``goal.py``)        ``interpret(situation) -> φ̂``    BaselineParse, HeaviestReading, IdealGoal
sub (``sub.py``)          ``decompose(φ̂, situation)``      PlanOrder, TreeDecomposition, IdealSub
world (``world.py``)      ``model(situation) -> M̂``        NoiseFreeWorld, AssumedWorld, LearnedWorld,
                                                           TrueWorld
plan (``plan.py``)        ``policy(ψ̂, M̂, situation)``      BfsOpenLoop, ClosedLoopPlanner,
                                                           SearchedOpenLoop, OptimalPlan
========================  ===============================  ==========================================

An agent is a choice of four parts (``agent.py``: ``Agent(goal, sub, world, plan)``), and the
hybrid A^S of Section 3.1 is ``agent.hybrid(S)``. What the modules are given is a
:class:`~crux_mj.modules.situation.Situation`; the data a world model learns from is a
:class:`~crux_mj.modules.world_log.TransitionLog`; the error events of Eqs. 13-16 are decided
exactly in ``events.py``.

The parsers, planners and models the parts wrap live where they did (``language``,
``logic``, ``rollouts``); this package is where an agent is assembled from them.
"""

from .agent import IDEAL, MODULES, Agent, Pipeline, comparable_pairs, subset_name, subsets
from .events import TOLERANCE, ErrorEvents, error_events, theorem1_bound, yardsticks
from .goal import BaselineParse, GoalModule, HeaviestReading, IdealGoal
from .plan import BfsOpenLoop, ClosedLoopPlanner, OptimalPlan, PlanModule, SearchedOpenLoop
from .situation import Situation
from .sub import IdealSub, PlanOrder, Subgoals, SubModule, TreeDecomposition, TreeSituation, visit_sequences
from .world import AssumedWorld, LearnedWorld, NoiseFreeWorld, TrueWorld, WorldModule
from .world_log import TransitionLog, collect_log

__all__ = [
    "IDEAL",
    "MODULES",
    "TOLERANCE",
    "Agent",
    "AssumedWorld",
    "BaselineParse",
    "BfsOpenLoop",
    "ClosedLoopPlanner",
    "ErrorEvents",
    "GoalModule",
    "HeaviestReading",
    "IdealGoal",
    "IdealSub",
    "LearnedWorld",
    "NoiseFreeWorld",
    "OptimalPlan",
    "Pipeline",
    "PlanModule",
    "PlanOrder",
    "SearchedOpenLoop",
    "Situation",
    "SubModule",
    "Subgoals",
    "TransitionLog",
    "TreeDecomposition",
    "TreeSituation",
    "TrueWorld",
    "WorldModule",
    "collect_log",
    "comparable_pairs",
    "error_events",
    "subset_name",
    "subsets",
    "theorem1_bound",
    "visit_sequences",
    "yardsticks",
]
