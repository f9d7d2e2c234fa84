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
"""

try:
    import gymnasium
except ImportError as exc:  # an optional extra: the core package never imports it
    raise ImportError('crux_mj.envs needs Gymnasium: pip install "crux-mj[gym]"') from exc

from .adapter import agent_policy
from .gridvisit import GridVisitEnv

#: The registered id.
ENV_ID = "crux_mj/GridVisit-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="crux_mj.envs.gridvisit:GridVisitEnv")

__all__ = ["ENV_ID", "GridVisitEnv", "agent_policy"]
