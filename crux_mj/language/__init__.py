"""Language: reading an instruction into formal tasks, the baseline's single parse and CRUX's candidates.

May import ``crux_mj.logic`` and the layers before it.
"""
