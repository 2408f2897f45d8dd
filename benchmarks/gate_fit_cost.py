"""What fitting RIL's gate costs at its default sizes, counterfactual against CEM, on the same parts.

Per world: RL (DQN under an update cap) and IL (BC on the world's demonstrations) are trained once with one seed;
then the same integrated policy's gate is fitted from w = 0.5 by each method at `GateConfig`'s defaults (1,500
fitting maps, 1,000 selection maps; counterfactual: 3 rounds x 2,000 states x 8 rollouts; CEM: 6 generations x
16 gates), and each fit's seconds, its kept gate and its success on the selection maps are printed, with the
ratio of the two fits' seconds. After the counterfactual fit it also times the two selection-map rollouts that
its references no longer replay (the kept gate and w = 0.5, already played when the gate was selected: what that
reuse saves). One torch thread.

    .venv/bin/python benchmarks/gate_fit_cost.py --worlds default rooms-blind
    .venv/bin/python benchmarks/gate_fit_cost.py --worlds minigrid-8x8 --small    # the suite's sizes
"""

from __future__ import annotations

import argparse
import copy
import time
from dataclasses import replace

import torch

from rilnav.agents.api import train
from rilnav.agents.base.validation_maps import GATE_FIT, SELECTION
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.gate import IntegratedPolicy, gate_for
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_fit import train_gate
from rilnav.evaluate import run_episodes
from rilnav.experiments.compare import CompareConfig, ril_config
from rilnav.worlds import catalog


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["default", "rooms-blind"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--updates", type=int, default=8000, help="RL's gradient-update cap")
    parser.add_argument("--small", action="store_true",
                        help="RIL's small validation sizes, as the suite runs them (CompareConfig.small_validation), "
                             "instead of GateConfig's defaults")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| world | method | fit seconds | kept | selection success (w = 0.5 -> kept) |")
    print("|---|---|---:|---|---|")
    for name in args.worlds:
        world = catalog.get(name).world
        rl = train("rl", world, seed=args.seed, algo_config=DQNConfig(iterations=args.updates, check_learning=False))
        il = train("il", world, seed=args.seed)
        defaults = ril_config(CompareConfig(small_validation=True)).gate if args.small else GateConfig()
        fitting = GATE_FIT.maps(world, args.seed, defaults.train_maps)
        selection = SELECTION.maps(world, args.seed, defaults.selection_maps)
        even = IntegratedPolicy(rl, il, gate_for(rl, il), defaults.temperature)
        before = run_episodes(even, world, selection).summary().success_rate
        seconds = {}
        for method in ("cem", "counterfactual"):
            policy = IntegratedPolicy(rl, il, copy.deepcopy(even.gate), defaults.temperature)
            clock = time.perf_counter()
            log = train_gate(policy, world, fitting, selection, replace(defaults, method=method), seed=args.seed)
            seconds[method] = time.perf_counter() - clock
            after = run_episodes(policy, world, selection).summary().success_rate
            kept = log.kept_round or log.kept
            print(f"| {name} | {method} | {seconds[method]:.0f} | {kept} | {before:.3f} -> {after:.3f} |", flush=True)
        clock = time.perf_counter()
        for weight in (0.5, None):
            run_episodes(IntegratedPolicy(rl, il, policy.gate, defaults.temperature, fixed_weight=weight), world,
                         selection)
        print(f"| {name} | counterfactual: the 2 reference rollouts it reuses | {time.perf_counter() - clock:.1f} | | |",
              flush=True)
        print(f"| {name} | counterfactual / CEM | {seconds['counterfactual'] / seconds['cem']:.2f}x | | |",
              flush=True)


if __name__ == "__main__":
    main()
