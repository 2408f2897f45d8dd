"""Fitting the gate's W and b on validation maps, by one of two methods: counterfactual training (the default,
`gate_counterfactual`: logistic regression on what each decision is worth) or a cross-entropy method on the
greedy return (`gate_cem`). Either keeps a fitted gate only where it beats the untrained one (w = 0.5) on other
validation maps, the selection maps, where the references are played too (`gate_selection`)."""

from __future__ import annotations

import time

import numpy as np

from rilnav.agents.integration.gate import IntegratedPolicy
from rilnav.agents.integration.gate_cem import train_cem
from rilnav.agents.integration.gate_config import GateConfig, GateLog
from rilnav.agents.integration.gate_counterfactual import train_counterfactual
from rilnav.agents.integration.gate_selection import references
from rilnav.worlds import World

FITS = {"counterfactual": train_counterfactual, "cem": train_cem}


def train_gate(policy: IntegratedPolicy, world: World, train_seeds: np.ndarray, selection_seeds: np.ndarray,
               config: GateConfig, seed: int = 0) -> GateLog:
    """Fit `policy.gate` in place to raise the integrated policy's greedy return on validation maps, by
    `config.method`."""
    start = time.perf_counter()
    train_seeds = np.asarray(train_seeds, dtype=np.uint64)
    log = GateLog(method=config.method)
    played = FITS[config.method](policy, world, train_seeds, selection_seeds, config, log, seed=seed)
    log.references = references(policy, world, selection_seeds, played)
    log.seconds = time.perf_counter() - start
    return log
