"""The suite's reference policies: each named world's expert (its true planner), its demonstrator where that is
another policy, and a random policy, on the world's first N test maps (the `expert_success` of the world files).

    .venv/bin/python benchmarks/suite_experts.py [--maps 1000] [--worlds NAME ...]
"""

from __future__ import annotations

import argparse
import time

from rilnav.evaluate import evaluate
from rilnav.policy import RandomPolicy
from rilnav.worlds import catalog


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=1000, help="test maps per world")
    parser.add_argument("--worlds", nargs="+", default=None, help="named worlds (default: all)")
    args = parser.parse_args()
    print(f"{'world':16s} {'policy':13s} {'success':>8s} {'collision':>10s} {'timeout':>8s} {'seconds':>8s}")
    for name in args.worlds or catalog.names():
        named = catalog.get(name)
        world = named.test_world
        maps = world.seeds.test(args.maps)
        policies = {"expert": world.planner()}
        if getattr(named.world, "demonstrator", "expert") != "expert":
            policies["demonstrator"] = named.world.expert()
        policies["random"] = RandomPolicy(0, world.n_actions)
        for label, policy in policies.items():
            if policy is None:
                continue
            start = time.perf_counter()
            r = evaluate(policy, world, maps)
            print(f"{name:16s} {label:13s} {r.success_rate:8.3f} {r.collision_rate:10.3f} {r.timeout_rate:8.3f} "
                  f"{time.perf_counter() - start:8.1f}", flush=True)


if __name__ == "__main__":
    main()
