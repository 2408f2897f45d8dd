"""Do the learners that use demonstrations reach DQN's success with half its episodes?

Reads two `rilnav compare` documents of the same world, seeds and test maps: one with DQN ("rl") at its full
budget, one with the demonstration learners at a smaller one, and pairs each learner's per-map outcomes with
DQN's on the same seeds and maps (`rilnav.experiments.paired.compare_pair`).

    .venv/bin/rilnav compare --seeds 5 --out out/compare-baselines                     # DQN at 1,000 episodes
    .venv/bin/rilnav compare --seeds 5 --episodes 500 --algos il dqfd jsrl --out out/compare-half
    .venv/bin/python benchmarks/half_budget.py out/compare-baselines/compare.json out/compare-half/compare.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rilnav.experiments.compare_report import difference_text
from rilnav.experiments.paired import WORSE, compare_pair


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("full", help="compare.json with rl at the full budget")
    parser.add_argument("half", help="compare.json with the learners at the smaller budget")
    parser.add_argument("--algos", nargs="+", default=["dqfd", "jsrl"], help="learners of HALF to pair with rl")
    args = parser.parse_args(argv)
    full, half = (json.loads(Path(path).read_text()) for path in (args.full, args.half))
    for key in ("world",):
        if full["config"][key] != half["config"][key]:
            sys.exit(f"the two comparisons ran in different worlds: {full['config'][key]} vs {half['config'][key]}")
    if (full["config"]["compare"]["test_maps"], len(full["per_seed"])) != \
            (half["config"]["compare"]["test_maps"], len(half["per_seed"])):
        sys.exit("the two comparisons differ in test maps or seeds")
    budget = {name: doc["config"]["compare"]["episodes"] for name, doc in (("full", full), ("half", half))}
    dqn = [row["outcomes"]["rl"] for row in full["per_seed"]]
    dqn_success = full["results"]["rl"]["success_rate"]["mean"]
    print(f"DQN at {budget['full']} episodes: success {dqn_success:.3f} "
          f"({len(dqn)} seeds x {full['config']['compare']['test_maps']} test maps)")
    for name in args.algos:
        records = [row["outcomes"][name] for row in half["per_seed"]]
        pair = compare_pair(name, "rl", records, dqn)
        found = pair.differences["success_rate"]
        mean = half["results"][name]["success_rate"]["mean"]
        reaches = "does not reach" if found.verdict == WORSE else "reaches"  # at least DQN's: not worse
        print(f"{name} at {budget['half']} episodes: success {mean:.3f}; minus DQN at {budget['full']}: "
              f"{found.verdict}, {difference_text(found)} -> {reaches} DQN's success with "
              f"{budget['half'] / budget['full']:.0%} of its episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
