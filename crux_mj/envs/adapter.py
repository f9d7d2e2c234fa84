"""The package's agents driving ``crux_mj/GridVisit-v0``: the plan an agent decides for the env's episode."""

from __future__ import annotations

import gymnasium as gym

from ..agents.episode import decide
from ..config import AgentConfig, RunConfig
from ..errors import ConfigError
from ..rollouts.models import make_world_model
from ..rollouts.request import WorldModel
from ..world.physics import Physics
from .gridvisit import GridVisitEnv


def agent_policy(
    env: gym.Env,
    agent: str = "crux",
    agent_cfg: AgentConfig | None = None,
    world_model: str | WorldModel = "mujoco",
) -> tuple[int, ...]:
    """The actions ``agent`` decides for the episode ``env`` has just been reset to, to feed to ``env.step`` in order.

    The decision is :func:`~crux_mj.agents.episode.decide`'s, as ``crux-mj episode`` makes it:
    from the env's live simulation before its start perturbation (the task's nominal start,
    which the agents plan from: they do not see the perturbation), on the env's noise regime,
    with CRUX's candidates and rollouts drawn from the episode's own seed streams. So after
    ``env.reset(seed=s)`` the plan is that of ``crux-mj episode --seed s``, and executing it
    in the env gives that episode's outcome. The plan runs open loop, as in the paper.

    Args:
        env: A ``crux_mj/GridVisit-v0`` env (wrapped or not), reset and not yet stepped.
        agent: ``baseline`` or ``crux``.
        agent_cfg: CRUX's budget (K, N, delta, scoring); the CLI's defaults unless given.
        world_model: Where CRUX's rollouts run: a name (``mujoco``, ``mujoco-reference``,
            ``grid``; made and closed here) or a world model to reuse.

    Raises:
        ConfigError: If ``env`` is not this env, has not been reset or has been stepped, the agent
            is unknown, or ``agent_cfg`` asks for closed loop (the env is stepped open loop).
    """
    grid = env.unwrapped
    if not isinstance(grid, GridVisitEnv):
        raise ConfigError(f"agent_policy drives a crux_mj/GridVisit-v0 env, got {grid!r}")
    if grid.task is None or grid.elapsed_actions:
        raise ConfigError("call agent_policy right after env.reset(): the agents decide once, at the episode's start")
    agent_cfg = AgentConfig() if agent_cfg is None else agent_cfg
    if agent_cfg.closed_loop:
        raise ConfigError("agent_policy plans open loop: pass an AgentConfig with closed_loop=False")
    cfg = RunConfig(grid.arena, grid.task_config, grid.noise, agent_cfg)
    model = make_world_model(world_model) if isinstance(world_model, str) else world_model
    try:
        decision = decide(agent, Physics(cfg.arena, grid.task), cfg, model, grid.streams)
    finally:
        if isinstance(world_model, str):
            model.close()
    return decision.chosen.plan.actions
