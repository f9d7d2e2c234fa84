"""Logic: formal tasks (LTLf without Next), their automata over cells, and the planner that reads them.

May import ``crux_mj.world`` (the grid), ``crux_mj.config`` and ``crux_mj.errors``.
"""
