"""The IBRL-style switch's training cost per seed per gradient update, its seeds alone and trained together, against
the DQN's (`train_dqn_group`) with the same seeds and budget, measured side by side in one run on one core.

Each case trains `--updates` gradient updates per seed on the default world (egocentric observations, the DQN's
defaults: 128-128, batch 128, mirror augmentation; replay ratio 2, the default before 2026-12-25, pinned), from
the first step: collection, sampling, the updates and target copies, everything a run spends. The switch's critic
has 5 heads and its replay starts with
200 expert demonstrations; its IL part is one BC trained once beforehand (not timed). Every case is repeated
`--repeats` times, interleaved so that drifting machine load hits them alike; the median is printed, with its ratio
to the DQN's seeds trained together.

    .venv/bin/python benchmarks/ibrl_switch_cost.py [--updates 2000] [--seeds 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from rilnav.agents.base.policies import BCPolicy
from rilnav.agents.bc.bc import BCConfig, train_bc
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Member, train_dqn_group
from rilnav.agents.dqn.ensemble_critic import CriticMember, train_critic_ensembles
from rilnav.agents.dqn.replay import demonstration_transitions
from rilnav.agents.integration.switch import switch_actions
from rilnav.expert.collect import collect_demonstrations
from rilnav.worlds import catalog

HEADS = 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    world = catalog.get("default").world
    config = DQNConfig(episodes=None, iterations=args.updates, replay_ratio=2.0, check_learning=False)
    demos = collect_demonstrations(world, 200, seed=0)
    network, _ = train_bc(demos, BCConfig(check_learning=False), seed=0)
    il = BCPolicy(network, world, {}, 0)
    prefill = demonstration_transitions(demos, config.n_step, config.gamma)
    seeds = list(range(args.seeds))

    def choose(head_q, obs):
        return switch_actions(head_q, il.scores(obs), 1.0)

    def switch_members(chosen):
        return [CriticMember(seed, choose, prefill) for seed in chosen]

    cases = {
        "DQN, seeds together": lambda: train_dqn_group(world, config, [Member(seed) for seed in seeds]),
        "IBRL switch, seeds alone": lambda: [train_critic_ensembles(world, config, HEADS, switch_members([seed]))
                                             for seed in seeds],
        "IBRL switch, seeds together": lambda: train_critic_ensembles(world, config, HEADS, switch_members(seeds)),
    }
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, case in cases.items():
            start = time.perf_counter()
            case()
            times[name].append((time.perf_counter() - start) / (args.updates * len(seeds)))
    reference = statistics.median(times["DQN, seeds together"])
    print(f"default world, {args.seeds} seeds x {args.updates} updates, {HEADS} heads, median of {args.repeats}:")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"  {name:30s} {1000 * median:6.2f} ms per seed-update  ({median / reference:.2f}x the DQN's)")


if __name__ == "__main__":
    main()
