"""Which observation lets IL learn the way from the mover-blind demonstrator: BC trained on one world's blind
demonstrations under several observation modes, each tested on the same test maps, beside the demonstrator.

    .venv/bin/python benchmarks/blind_observations.py [--worlds rooms-blind large-blind] [--seeds 2]
        [--num-demos 1000] [--maps 500] [--views 5 7 9] [--grid]

The demonstrator plays the same actions whatever the learner observes, so the demonstrations differ only in what
is recorded; the gap between IL and the demonstrator is what the observation hides.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from rilnav.agents.api import train
from rilnav.evaluate import evaluate
from rilnav.worlds import catalog
from rilnav.worlds.gridnav import GridNavWorld


def variants(world: GridNavWorld, views: list[int], grid: bool) -> dict[str, GridNavWorld]:
    """The world under each observation: egocentric windows of the given sizes, and the full grid."""
    def under(**obs: object) -> GridNavWorld:
        return GridNavWorld(world.config.replace(**obs), world.demonstrator, world.demo_noise)

    out = {f"egocentric {view}x{view}": under(obs_mode="egocentric", view_size=view) for view in views}
    if grid:
        out["grid"] = under(obs_mode="grid")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["rooms-blind", "large-blind"])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--num-demos", type=int, default=1000)
    parser.add_argument("--maps", type=int, default=500)
    parser.add_argument("--views", type=int, nargs="+", default=[5, 7, 9])
    parser.add_argument("--grid", action="store_true", help="also the full-grid observation (a CNN; slower)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'world':12s} {'observation':16s} {'IL success by seed':>24s} {'median':>7s} {'seconds':>8s}")
    for name in args.worlds:
        named = catalog.get(name)
        maps = named.test_world.seeds.test(args.maps)
        demonstrator = evaluate(named.world.expert(), named.test_world, maps).success_rate
        print(f"{name:12s} {'demonstrator':16s} {demonstrator:24.3f}", flush=True)
        for label, world in variants(named.world, args.views, args.grid).items():
            start, scores = time.perf_counter(), []
            for seed in range(args.seeds):
                policy = train("il", world, num_demos=args.num_demos, seed=seed)
                scores.append(evaluate(policy, world, maps).success_rate)
            shown = " ".join(f"{score:.3f}" for score in scores)
            print(f"{name:12s} {label:16s} {shown:>24s} {statistics.median(scores):7.3f} "
                  f"{time.perf_counter() - start:8.1f}", flush=True)


if __name__ == "__main__":
    main()
