"""Expert planner quality: success, collision and timeout rates of the expert, the plain shortest path
(blind to the moving agents) and a random policy on the fixed test maps of several worlds, and on the
hand-made maps of tests/test_expert.py plus a one-lane corridor the expert does not master.

    .venv/bin/python benchmarks/expert_quality.py [--maps 1000]
"""

from __future__ import annotations

import argparse

import numpy as np

from rilnav import GridNavConfig
from rilnav.evaluate import evaluate
from rilnav.expert import ExpertPolicy, ShortestPathPolicy
from rilnav.policy import RandomPolicy

WORLDS = {
    "default (10x10, 10 obstacles, 3 agents)": GridNavConfig(),
    "hard (10x10, 20 obstacles, 6 agents)": GridNavConfig(n_obstacles=20, n_agents=6),
    "large (20x20, 40 obstacles, 12 agents)": GridNavConfig(height=20, width=20, n_obstacles=40, n_agents=12,
                                                             max_steps=200),
    "map: detour": GridNavConfig(layout="A..o..G\n.XXXXX.\n......."),
    "map: gate": GridNavConfig(layout="...X...\nA..o..G\n...X..."),
    "map: sidestep": GridNavConfig(layout="......\nA.o..G\n......"),
    "map: one-lane corridor with niches": GridNavConfig(layout="XXX.XXX.XX\nA....o...G\nXXXXXXXXXX"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=1000, help="test maps per world")
    args = parser.parse_args()
    print(f"{'world':42s} {'policy':14s} {'success':>8s} {'collision':>10s} {'timeout':>8s} {'steps to goal':>14s}")
    for name, config in WORLDS.items():
        for label, policy in (("expert", ExpertPolicy(config)), ("shortest path", ShortestPathPolicy(config)),
                              ("random", RandomPolicy(0))):
            r = evaluate(policy, config, n_maps=args.maps)
            steps = "-" if np.isnan(r.time_to_goal_steps) else f"{r.time_to_goal_steps:.1f}"
            print(f"{name:42s} {label:14s} {r.success_rate:8.3f} {r.collision_rate:10.3f} {r.timeout_rate:8.3f} "
                  f"{steps:>14s}")


if __name__ == "__main__":
    main()
