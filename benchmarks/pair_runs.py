"""Paired comparisons of policies from two `rilnav compare` runs on the same world, seeds and test maps.

`rilnav compare` pairs the learners of one run; this pairs a learner of one run with a learner of another, on the
per-map outcomes both runs keep (`rilnav.experiments.paired.compare_pair`): for example a learner trained with
half the episodes against DQN at the full budget, or a learner rerun after a change against RIL.

    .venv/bin/rilnav compare --seeds 5 --out out/compare-baselines                      # every learner
    .venv/bin/rilnav compare --seeds 5 --episodes 500 --algos il dqfd jsrl --out out/compare-half
    .venv/bin/python benchmarks/pair_runs.py out/compare-half/compare.json:dqfd out/compare-baselines/compare.json:rl
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rilnav.experiments.compare_report import difference_text
from rilnav.experiments.paired import compare_pair

METRICS = ("success_rate", "collision_rate", "average_reward")


def side(spec: str) -> tuple[dict, str, str]:
    """(document, algorithm, label) of "FILE:ALGO"."""
    path, _, algo = spec.rpartition(":")
    if not path or not algo:
        sys.exit(f"{spec!r}: give FILE:ALGO, e.g. out/compare/compare.json:rl")
    document = json.loads(Path(path).read_text())
    if algo not in document["per_seed"][0]["outcomes"]:
        sys.exit(f"{path} has no {algo!r} (it has {', '.join(document['per_seed'][0]['outcomes'])})")
    return document, algo, f"{algo} ({document['config']['compare']['episodes']} episodes, {Path(path).parent.name})"


def _summary(document: dict, algo: str) -> dict:
    """A policy's summary metrics: a learner's (`results`) or one of RIL's ablations' (`ablations`: its parts)."""
    return document["results"][algo] if algo in document["results"] else document["ablations"][algo]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("subject", help="FILE:ALGO, e.g. out/compare-half/compare.json:dqfd")
    parser.add_argument("others", nargs="+", help="FILE:ALGO to compare it with")
    args = parser.parse_args(argv)
    first, algo, label = side(args.subject)
    for spec in args.others:
        second, other, other_label = side(spec)
        for key in ("world",):
            if first["config"][key] != second["config"][key]:
                sys.exit(f"{args.subject} and {spec} ran in different worlds")
        if [row["seed"] for row in first["per_seed"]] != [row["seed"] for row in second["per_seed"]] or \
                first["config"]["compare"]["test_maps"] != second["config"]["compare"]["test_maps"]:
            sys.exit(f"{args.subject} and {spec} differ in seeds or test maps")
        pair = compare_pair(algo, other, [row["outcomes"][algo] for row in first["per_seed"]],
                            [row["outcomes"][other] for row in second["per_seed"]])
        means = {name: _summary(document, key)["success_rate"]["mean"]
                 for name, document, key in (("first", first, algo), ("second", second, other))}
        print(f"{label} (success {means['first']:.3f}) vs {other_label} (success {means['second']:.3f}):")
        for metric in METRICS:
            found = pair.differences[metric]
            print(f"  {metric}: {found.verdict}, {difference_text(found)} ({found.seeds} seeds x {found.maps} maps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
