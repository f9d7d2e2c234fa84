"""Input and output: results files written atomically, Rerun recordings, offscreen frames, the viewer.

The only part that imports ``rerun``. May import ``crux_mj.agents`` and the layers before it.
"""
