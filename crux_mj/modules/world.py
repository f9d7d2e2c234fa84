"""The world model, M_world: D -> M̂ (the paper's Eq. 6), and its ideal M*_world, which returns the true environment.

M̂ is an :class:`~crux_mj.rollouts.abstract_model.AbstractModel`: the discrete slip and start
model, which predicts MuJoCo within sampling error (experiments/README.md, "The abstract
model against MuJoCo"), so a world model is wrong exactly where its p_slip or start radius
is. The implementations:

* :class:`TrueWorld` (ideal): the true regime's model (it reads ``situation.truth``);
* :class:`NoiseFreeWorld`: no slip and no start offset, the world the paper's BFS planner assumes;
* :class:`AssumedWorld`: a stated prior, such as ``p_slip = 0.05``, whatever the data say;
* :class:`LearnedWorld`: maximum likelihood from the first |D| transitions of the situation's
  log (:mod:`crux_mj.modules.world_log`); with no data, the stated prior it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

from ..config import check_int
from ..errors import ConfigError
from ..rollouts.abstract_model import AbstractModel
from .situation import Situation
from .world_log import RadiusEstimate, SlipEstimate, radius_estimate, slip_estimate


class WorldModule(Protocol):
    """M_world: the model of the environment an agent plans in."""

    name: str

    def model(self, situation: Situation) -> AbstractModel:
        """M̂ for the situation (its arena and nominal start, with the module's noise)."""
        ...


@dataclass(frozen=True)
class TrueWorld:
    """M*_world: the true environment."""

    name: str = "ideal: true model"

    def model(self, situation: Situation) -> AbstractModel:
        """M (reads the truth)."""
        return situation.truth


@dataclass(frozen=True)
class NoiseFreeWorld:
    """No slip and no start offset: the world a shortest-path planner takes for granted."""

    name: str = "noise-free"

    def model(self, situation: Situation) -> AbstractModel:
        """No slip, no start offset (reads the grid and the start)."""
        return AbstractModel(situation.grid_size, situation.start_index, 0.0, 0)


@dataclass(frozen=True)
class AssumedWorld:
    """A stated prior: slip probability ``p_slip`` and start radius ``start_radius``, whatever the data say.

    Raises:
        ConfigError: If either is out of range.
    """

    p_slip: float
    start_radius: int
    name: str = "assumed"

    def __post_init__(self) -> None:
        AbstractModel(2, 0, self.p_slip, self.start_radius)  # the model's own checks

    def model(self, situation: Situation) -> AbstractModel:
        """The stated values (reads the grid and the start)."""
        return AbstractModel(situation.grid_size, situation.start_index, self.p_slip, self.start_radius)


@dataclass(frozen=True)
class Fit:
    """What a learned world model found: the model and the estimates behind it."""

    model: AbstractModel
    slip: SlipEstimate
    radius: RadiusEstimate


@dataclass(frozen=True)
class LearnedWorld:
    """p_slip and the start radius by maximum likelihood from the first ``transitions`` of the situation's log.

    A parameter the data cannot estimate (no trial, no start) keeps the prior's value.

    Attributes:
        transitions: |D|.
        prior: The model's values without data.

    Raises:
        ConfigError: If ``transitions`` is negative.
    """

    transitions: int
    prior: AssumedWorld
    name: str = "learned"

    def __post_init__(self) -> None:
        check_int("transitions", self.transitions, 0)

    def fit(self, situation: Situation) -> Fit:
        """M̂ with its estimates.

        Raises:
            ConfigError: If the situation holds fewer transitions than |D|.
        """
        log = situation.log
        if self.transitions and (log is None or log.transitions < self.transitions):
            held = 0 if log is None else log.transitions
            raise ConfigError(
                f"a world model of |D| = {self.transitions} needs that many transitions; the log has {held}"
            )
        prior = self.prior.model(situation)
        if log is None:
            return Fit(prior, slip_estimate_empty(), RadiusEstimate(0, None, (0, 0)))
        data = log.first(self.transitions)
        slip, radius = slip_estimate(data), radius_estimate(data)
        model = replace(
            prior,
            p_slip=prior.p_slip if slip.p_hat is None else slip.p_hat,
            start_radius=prior.start_radius if radius.r_hat is None else radius.r_hat,
        )
        return Fit(model, slip, radius)

    def model(self, situation: Situation) -> AbstractModel:
        """M̂ of :meth:`fit`, fitted once per situation (reads the grid, the start and the log)."""
        return situation.memo(("fit", self), lambda: self.fit(situation)).model


def slip_estimate_empty() -> SlipEstimate:
    """The estimate of no data."""
    return SlipEstimate(0, 0, None, (0.0, 1.0))
