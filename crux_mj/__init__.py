"""crux-mj: CRUX multi-hypothesis interpretation with counterfactual rollouts in MuJoCo.

The flow runs one way: instruction -> candidate interpretations -> decomposition ->
plan -> counterfactual rollouts -> selection -> execution -> recording and metrics.
"""

__version__ = "0.1.0"
