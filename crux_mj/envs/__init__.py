"""Gymnasium environments, the optional extra ``crux-mj[gym]``.

Importing this package registers ``crux_mj/GridVisit-v0``
(:class:`~crux_mj.envs.gridvisit.GridVisitEnv`) with Gymnasium;
:func:`~crux_mj.envs.adapter.agent_policy` lets the baseline and CRUX drive it::

    import gymnasium as gym
    import crux_mj.envs
    env = gym.make("crux_mj/GridVisit-v0", noise="moderate")
    obs, info = env.reset(seed=3)
    for action in crux_mj.envs.agent_policy(env, agent="crux"):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break

The registration's ``max_episode_steps`` (the :class:`~gymnasium.wrappers.TimeLimit`) is
:data:`DEFAULT_HORIZON`, the env's own horizon for the default arena and task. An env made
with another ``task`` (or ``arena``) has another horizon: pass it as well,
``gym.make(ENV_ID, task=TaskConfig(horizon_actions=50), max_episode_steps=50)``. A longer
limit never fires (the env truncates itself at its horizon); a shorter one cuts episodes
before the env judges them, so a safety task would end unjudged, with reward 0.
"""

try:
    import gymnasium
except ImportError as exc:  # an optional extra: the core package never imports it
    raise ImportError('crux_mj.envs needs Gymnasium: pip install "crux-mj[gym]"') from exc

from ..config import ArenaConfig, TaskConfig
from .adapter import agent_policy
from .gridvisit import GridVisitEnv

#: The registered id.
ENV_ID = "crux_mj/GridVisit-v0"
#: The registration's ``max_episode_steps``: the horizon of ``GridVisitEnv()`` (30 actions on the 6x6 grid, 3 objects).
DEFAULT_HORIZON = TaskConfig().horizon(ArenaConfig())

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID, entry_point="crux_mj.envs.gridvisit:GridVisitEnv", max_episode_steps=DEFAULT_HORIZON
    )

__all__ = ["DEFAULT_HORIZON", "ENV_ID", "GridVisitEnv", "agent_policy"]
