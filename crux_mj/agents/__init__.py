"""Agents: the baseline, CRUX and the optimal policy deciding on the live simulation, and the episode that executes
their choice.

May import ``crux_mj.rollouts``, ``crux_mj.language``, ``crux_mj.logic``, ``crux_mj.world`` and the base modules.
"""
