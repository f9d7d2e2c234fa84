"""Rollouts: the one interface (request in, result out), the rules written once, and the world models.

``request`` defines :class:`RolloutRequest` / :class:`RolloutResult`; ``rules`` the rules of a
rollout; ``kernel`` (with ``native``) the compiled engine that ``engine`` drives for real
physics (``mujoco``) and the abstract grid (``grid``); ``reference`` the one-step Python
version (``mujoco-reference``, also the live episode's execution); ``models`` builds them by
name; ``limit`` measures MuJoCo's own speed, the engine's yardstick. ``abstract_model`` is the
paper's discrete model computed exactly (policies' success, the optimal policy M*_plan as a move
table) and ``plan_search`` searches it for open-loop plans: both for search and bounds, not for
reported outcomes.

May import ``crux_mj.logic``, ``crux_mj.world`` and the base modules; ``mujoco`` is imported here.
"""
