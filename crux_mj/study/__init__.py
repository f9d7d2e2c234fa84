"""Studies: the paper's reproduction (protocol, runner, tables, Figure 1) and the engine's benchmark.

May import every layer before it; ``crux_mj.cli`` sits on top.
"""
