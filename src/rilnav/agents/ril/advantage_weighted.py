"""The advantage-weighted mixture learner: a RIL run's fine-tuned RL and IL parts mixed as pi_il(a|s) exp(A_rl(s, a)
/ lambda) (`rilnav.agents.integration.advantage_weighting`), its one parameter fitted on RIL's gate-fitting
validation maps and its greedy metrics reported on RIL's selection maps, as the Q-threshold's are."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rilnav.agents.base.entry import Algorithm, Role, TrainRequest
from rilnav.agents.integration.advantage_weighting import AdvantageWeightedPolicy, TemperatureFit, fit_temperature
from rilnav.agents.ril.threshold import ThresholdConfig, train_over_ril


@dataclass(frozen=True)
class AdvantageWeightedConfig(ThresholdConfig):
    """The fit of lambda: RIL's config (when no RIL run is given), the quantiles of the swap points tried besides 0
    and +inf, and the maps (the Q-threshold's fields and defaults)."""


def train(request: TrainRequest) -> AdvantageWeightedPolicy:
    """The registry's train function: the RIL run's parts (given in `parts`, or trained here), lambda fitted on
    RIL's gate-fitting maps, the greedy metrics on its selection maps."""
    def fit(ril, maps: np.ndarray, config: AdvantageWeightedConfig
            ) -> tuple[AdvantageWeightedPolicy, TemperatureFit]:
        log = fit_temperature(ril.rl, ril.il, ril.temperature, request.world, maps, config.candidates)
        return AdvantageWeightedPolicy(ril.rl, ril.il, log.temperature, request.world, config.to_dict(),
                                       request.seed), log

    return train_over_ril(request, fit)


ENTRY = Algorithm(name="advantage-weighted", label="Advantage-weighted",
                  summary="RIL's parts mixed as pi_IL(a|s) exp(A_RL(s,a) / lambda) (after AWR and AWAC), lambda "
                  "fitted on validation maps", config_type=AdvantageWeightedConfig, train=train,
                  policy_type=AdvantageWeightedPolicy, budgets=("episodes", "iterations"), demonstrations=True,
                  reuses=("ril",), role=Role.INTEGRATION, by_default=False)
