"""The Q-threshold learner: a RIL run's fine-tuned RL and IL parts arbitrated by RL's Q-advantage
(`rilnav.agents.integration.arbitration`), its one parameter fitted on RIL's gate-fitting validation maps and its
greedy metrics reported on RIL's selection maps."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from rilnav.agents.base.entry import Algorithm, LearnerConfig, Role, TrainRequest
from rilnav.agents.base.needs import heaviest, networks_need, played_need, widest
from rilnav.agents.base.validation_maps import GATE_FIT, SELECTION
from rilnav.agents.integration.arbitration import ThresholdPolicy, fit_threshold
from rilnav.agents.ril.ril import RILConfig, train_ril_policy
from rilnav.checks import require_ints
from rilnav.evaluate import run_episodes
from rilnav.memory import Need
from rilnav.worlds import World


@dataclass(frozen=True)
class ThresholdConfig(LearnerConfig):
    """The threshold's fitting: RIL's config (when no RIL run is given), the quantiles tried and the maps."""

    ril: RILConfig = field(default_factory=RILConfig)
    """The RIL run whose parts are arbitrated, trained first only when none is given (`parts["ril"]`)."""
    candidates: int = 15
    """Quantiles of RL's advantage tried besides 0 and +inf (levels k / (candidates + 1), k = 1 .. candidates)."""
    train_maps: int = 1500
    """RIL's gate-fitting validation maps: where advantages are collected and every candidate is scored."""
    selection_maps: int = 1000
    """RIL's selection validation maps on which the chosen policy's greedy metrics are reported."""

    def __post_init__(self) -> None:
        if not isinstance(self.ril, RILConfig):
            raise ValueError(f"ril={self.ril!r} must be a RILConfig")
        require_ints(self, ("candidates",), low=0)
        require_ints(self, ("train_maps",), high=GATE_FIT.size)
        require_ints(self, ("selection_maps",), high=SELECTION.size)

    def with_budgets(self, episodes: int | None, iterations: int | None) -> ThresholdConfig:
        """This config with these budgets on its RIL's RL part."""
        return replace(self, ril=self.ril.with_budgets(episodes, iterations))

    def unchecked(self) -> ThresholdConfig:
        return replace(self, ril=self.ril.unchecked())

    @classmethod
    def matched(cls, ril: RILConfig) -> ThresholdConfig:
        """The threshold in a comparison: RIL's config, and as many training and selection maps as RIL's gate gets
        (so a comparison with small validation budgets stays small)."""
        return cls(ril=ril, train_maps=ril.gate.train_maps, selection_maps=ril.gate.selection_maps)

    def needs(self, world: World, transitions: int) -> list[Need]:
        """The larger of RIL's run (counted even where one is given: the estimate comes before the parts) and the
        fit's batch of every candidate on every training map."""
        hidden = widest(self.ril.dqn.hidden, self.ril.bc.hidden)
        fit = [networks_need(world, 2, "the RL and IL parts' networks", hidden),
               *played_need(world, (self.candidates + 2) * self.train_maps, 2, "candidates x train_maps", hidden)]
        return heaviest(self.ril.needs(world, transitions), fit)

    @classmethod
    def from_dict(cls, data: dict) -> ThresholdConfig:
        return cls(**{key: RILConfig.from_dict(value) if key == "ril" else value for key, value in data.items()})


def train(request: TrainRequest) -> ThresholdPolicy:
    """The registry's train function: the fine-tuned parts of the RIL run in `parts` (or of one trained here with
    `config.ril`), the threshold fitted on RIL's gate-fitting maps, its greedy metrics on RIL's selection maps."""
    def fit(ril, maps: np.ndarray, config: ThresholdConfig) -> tuple[ThresholdPolicy, Any]:
        log = fit_threshold(ril.rl, ril.il, ril.temperature, request.world, maps, config.candidates)
        return ThresholdPolicy(ril.rl, ril.il, log.threshold, request.world, config.to_dict(), request.seed), log

    return train_over_ril(request, fit)


def train_over_ril(request: TrainRequest, fit: Callable[[Any, np.ndarray, Any], tuple[Any, Any]]) -> Any:
    """A one-parameter arbitration of a RIL run's parts: the run in `parts` (or one trained here with
    `config.ril`), `fit(ril, maps, config) -> (policy, log)` on RIL's gate-fitting maps, and the policy's greedy
    metrics on RIL's selection maps. The log (a dataclass with `episodes_played`) goes into the metrics."""
    config = request.algo_config
    world, seed = request.world, request.seed
    ril = request.parts.get("ril")
    trained_here = ril is None
    if trained_here:
        ril = train_ril_policy(world, config.ril, request.demos, seed, request.device, on_phase=request.on_phase)
    policy, log = fit(ril, GATE_FIT.maps(world, seed, config.train_maps), config)
    policy.metrics = {"demonstrations": request.demos.n_episodes, "ril_trained": trained_here, **asdict(log)}
    if trained_here:
        policy.metrics["ril_metrics"] = ril.metrics
    selection = run_episodes(policy, world, SELECTION.maps(world, seed, config.selection_maps))
    policy.metrics |= {"selection": selection.summary().to_dict(),
                       "episodes_played": log.episodes_played + config.selection_maps}
    return policy


ENTRY = Algorithm(name="threshold", label="Q-threshold", summary="Q-threshold (after Nair et al. 2018's Q-filter, "
                  "and IBRL): RIL's RL action where its Q-advantage over IL's exceeds a threshold fitted on "
                  "validation maps", config_type=ThresholdConfig, train=train, policy_type=ThresholdPolicy,
                  budgets=("episodes", "iterations"), demonstrations=True, reuses=("ril",),
                  sweep_axes=("episodes", "iterations", "demos"), role=Role.INTEGRATION)
