"""Demonstration collection speed: wall seconds to collect N expert episodes on the default world with the
batched core (the issue's target: 5,000 episodes in at most 5 s), repeated, median printed.

    .venv/bin/python benchmarks/demos_collect.py [--episodes 5000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

from rilnav import GridNavConfig
from rilnav.expert.collect import collect_demonstrations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    config = GridNavConfig()
    collect_demonstrations(config, 10)  # compile the kernels outside the timing
    times, data = [], None
    for repeat in range(args.repeats):
        start = time.perf_counter()
        data = collect_demonstrations(config, args.episodes, seed=repeat)
        times.append(time.perf_counter() - start)
    assert data is not None
    summary = data.summary()
    median = statistics.median(times)
    print(f"{args.episodes} episodes ({summary['transitions']} transitions in the last run): median {median:.2f} s, "
          f"min {min(times):.2f} s, max {max(times):.2f} s over {args.repeats} runs; "
          f"{args.episodes / median:,.0f} episodes/s; expert success {summary['success_rate']:.3f}")


if __name__ == "__main__":
    main()
