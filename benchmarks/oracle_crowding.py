"""Where would the best gate lean on RL? The oracle gate (`rilnav.experiments.oracle`) between a saved RIL run's
parts, on the first test maps of its world: at the states where RL and IL disagree, by the number of moving agents
near the agent, the share the oracle decides for RL and for IL (the rest it leaves to w = 0.5: within the noise).

    python benchmarks/oracle_crowding.py out/gate/rooms-blind/runs/seed0/ril --maps 100
"""

from __future__ import annotations

import argparse

import torch

from rilnav.agents.api import load
from rilnav.experiments.oracle import oracle_outcomes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a RIL run directory")
    parser.add_argument("--maps", type=int, default=100, help="first test maps to play (default 100)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load(args.run)
    world = policy.world
    outcomes, log = oracle_outcomes(policy.rl, policy.il, world, world.seeds.test(args.maps), policy.temperature)
    print(f"{args.run}: oracle success {outcomes.summary().success_rate:.3f} on {args.maps} maps, "
          f"{log.disagreements} disagreements of {log.states} states, {log.seconds:.0f} s")
    print("near movers  disagreements  oracle: RL  oracle: IL  undecided")
    for level in sorted(log.by_near):
        total, rl, il = log.by_near[level]
        print(f"{level:>11}  {total:>13}  {rl / total:>10.2f}  {il / total:>10.2f}  {(total - rl - il) / total:>9.2f}")


if __name__ == "__main__":
    main()
