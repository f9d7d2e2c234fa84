"""crux-mj: CRUX multi-hypothesis interpretation with counterfactual rollouts in MuJoCo.

The flow runs one way, and so do the imports: a subpackage imports only from itself and
from those before it in this list.

1. ``config``, ``errors``, ``environment``: the base every part may use.
2. ``world``: grid, arena, physics, noise draws and seed streams, task sampling.
3. ``logic``: formal tasks, their automata over cells, the planner.
4. ``language``: instruction -> candidate interpretations.
5. ``rollouts``: the rollout interface, its rules, the compiled kernel, the world models.
6. ``agents``: the baseline and CRUX deciding, the episode executing.
7. ``io``: results files, recordings, rendering, the viewer.
8. ``envs``: the Gymnasium environment (the optional extra ``gym``; nothing else imports it).
9. ``study``: the paper's reproduction, the benchmarks, experiment files, the backends.
10. ``cli``: the ``crux-mj`` command.
"""

__version__ = "0.1.0"
