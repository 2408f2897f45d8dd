"""What a suite database cost: core seconds per world and learner (training plus testing, from each row's
`duration_seconds`), summed over seeds. A learner trained once for several worlds (`details.shared`) is counted in
the first of them only, and a transfer world's training in its training world only.

    .venv/bin/python benchmarks/suite_cost.py out/suite.db
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from rilnav.experiments.store import ResultsStore
from rilnav.experiments.suite import PREFIX


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("db")
    args = parser.parse_args()
    store = ResultsStore(args.db, create=False)
    cost: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    seeds: dict[str, set[int]] = defaultdict(set)
    counted: set[tuple[str, int, float]] = set()
    for row in store.rows():
        if not row["sweep"].startswith(PREFIX):
            continue
        world, details = row["sweep"].removeprefix(PREFIX), row.get("details") or {}
        seconds = row["duration_seconds"]
        train = details.get("train_seconds")
        if train is not None:
            seeds[world].add(row["seed"])
            key = (row["algo"], row["seed"], train)  # the same training seen again: count its test only
            if key in counted:
                seconds -= train
            counted.add(key)
        cost[world][row["algo"]] += seconds
    algos = sorted({algo for per in cost.values() for algo in per}, key=lambda a: (a in ("expert", "demonstrator",
                                                                                       "random"), a))
    print(f"{'world':16s} {'seeds':>5s} " + " ".join(f"{a[:8]:>8s}" for a in algos) + f" {'all':>8s}")
    total = 0.0
    for world, per in cost.items():
        total += sum(per.values())
        print(f"{world:16s} {len(seeds[world]):5d} " + " ".join(f"{per.get(a, 0):8.0f}" for a in algos)
              + f" {sum(per.values()):8.0f}")
    print(f"total core seconds {total:.0f} ({total / 3600:.2f} core-hours)")


if __name__ == "__main__":
    main()
