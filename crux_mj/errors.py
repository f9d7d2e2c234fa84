"""Exceptions that form part of crux-mj's interface.

Every error a user can cause by bad configuration, a bad instruction or a bad
output path is a subclass of :class:`CruxError`. The CLI turns any of them into a
single line on stderr and exit code 2.
"""

from __future__ import annotations


class CruxError(Exception):
    """Base class for errors a user can act on."""


class ConfigError(CruxError, ValueError):
    """A configuration value is out of range or inconsistent with another."""


class InstructionError(CruxError, ValueError):
    """An instruction is empty or names no object that exists in the arena."""


class UnsupportedTaskError(CruxError, ValueError):
    """A formal task lies outside the fragment a module can handle."""


class FormulaSyntaxError(CruxError, ValueError):
    """A formula in the text syntax does not parse; the message gives the position."""


class UnsatisfiableTaskError(CruxError, ValueError):
    """A task can never be satisfied, or not on the given layout from the given start."""


class OutputPathError(CruxError, OSError):
    """An output path is missing, unwritable, or would overwrite results."""


class ResultsMismatchError(CruxError):
    """Existing results on disk were produced by a different configuration."""


class EngineError(CruxError, RuntimeError):
    """The compiled rollout engine cannot run here (no usable MuJoCo C library); the message says what to use instead."""


class SimulationUnstableError(RuntimeError):
    """MuJoCo's simulation blew up (NaN, Inf or huge values in a rollout); a failed run, not bad input.

    MuJoCo resets the data and goes on when that happens, so the rollout's outcome would be
    meaningless; crux-mj stops instead. The CLI reports it, with the task and the seed, and exits 1.
    """


class RenderError(CruxError, RuntimeError):
    """Offscreen rendering is not possible here (no OpenGL context); the message says how to fix it."""
