"""What sharing envs between candidate policies saves (`rollout.copies`, `GymWorld.copied_episodes`): the
threshold fit's 17 candidates and 12 candidate gates around RIL's fitted one, scored on the same maps with one
env per candidate (the tiled batch) and with the copies that act alike sharing one env. Both must give the same
returns; the script checks that and prints the seconds and env steps of each.

    .venv/bin/python benchmarks/copied_episodes.py out/gate/minigrid-8x8/runs/seed0/ril --maps 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rilnav.agents.api import load
from rilnav.agents.integration import arbitration, gate_counterfactual
from rilnav.rollout import rollout
from rilnav.worlds.gym_adapter import GymEpisodes

STEPS = {"count": 0}


def counting(step):
    def counted(self, actions, active):
        STEPS["count"] += int(np.count_nonzero(active))
        return step(self, actions, active)
    return counted


def tiled(world, seeds, count, choose):
    return rollout(world, np.tile(seeds, count), choose)


def timed(label: str, run) -> np.ndarray:
    STEPS["count"] = 0
    start = time.perf_counter()
    returns = run()
    print(f"{label:44s} {time.perf_counter() - start:8.1f} s {STEPS['count']:10d} env steps")
    return returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ril_run")
    parser.add_argument("--maps", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    GymEpisodes.step = counting(GymEpisodes.step)
    policy = load(args.ril_run)
    world, seeds = policy.world, policy.world.seeds.validation(args.maps)
    advantages, _ = arbitration.disagreement_advantages(policy.rl, policy.il, policy.temperature, world, seeds)
    thresholds = arbitration.candidate_thresholds(advantages, 15)
    weight, bias = policy.gate.linear.weight.detach()[0], policy.gate.linear.bias.detach()
    noise = torch.as_tensor(np.random.default_rng(0).normal(size=(12, len(weight))), dtype=torch.float32)
    coefs, biases = weight + 0.5 * noise * weight.abs().mean(), bias.repeat(12) + torch.linspace(-2, 2, 12)
    cases = {"threshold fit (17 candidates)": lambda: arbitration.candidate_returns(
                 policy.rl, policy.il, world, seeds, thresholds),
             "counterfactual fit (12 candidate gates)": lambda: gate_counterfactual.candidate_returns(
                 policy, world, seeds, coefs, biases)}
    for name, run in cases.items():
        module = arbitration if name.startswith("threshold") else gate_counterfactual
        shared = timed(f"{name}, shared envs", run)
        real = module.copies
        module.copies = tiled
        try:
            alone = timed(f"{name}, one env each", run)
        finally:
            module.copies = real
        print(f"{'':44s} same returns: {bool(np.array_equal(shared, alone))}")


if __name__ == "__main__":
    main()
