"""DQN training cost per seed per gradient update: the path before seeds were trained together (rilnav at commit
`OLD_COMMIT`: one seed alone, 256-256 network, `torch.optim.Adam`) against today's (`train_dqn_group`), alone and
with several seeds batched, at several widths, measured side by side in one run on one core.

Each case trains `--updates` gradient updates (after the replay buffer's first `learning_starts` transitions) on
the default world with egocentric observations, replay ratio 2 (the default
before 2026-12-25, which the recorded figures used) and DQN's other defaults (batch 128, mirror augmentation,
Double-DQN targets), and is timed as a whole: collection, replay sampling, augmentation, the updates
and target copies, everything a training run spends. Its cost is the wall time divided by updates x seeds. The old
path runs in a subprocess on a git worktree of `OLD_COMMIT` (made here, removed afterwards); every case is
repeated `--repeats` times, interleaved so that drifting machine load hits them alike, and the median is printed
with its ratio to the old path.

    .venv/bin/python benchmarks/seed_groups.py [--updates 2000] [--repeats 3] [--device cpu|cuda] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from rilnav import GridNavConfig
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Member, train_dqn_group
from rilnav.worlds import as_world

OLD_COMMIT = "78eb824"
"""The last commit before seeds were trained together (and before the width was a field)."""
ROOT = Path(__file__).resolve().parents[1]
NEW_CASES = (((256, 256), 1), ((256, 256), 5), ((128, 128), 1), ((128, 128), 5), ((64, 64), 1), ((64, 64), 5))
"""(widths, seeds trained together)."""

OLD_SNIPPET = """
import sys, time, torch
torch.set_num_threads(1)
from rilnav import GridNavConfig
from rilnav.agents.dqn.dqn import train_dqn
from rilnav.agents.dqn.config import DQNConfig
from rilnav.worlds import as_world
world = as_world(GridNavConfig(obs_mode="egocentric"))
updates = int(sys.argv[1])
train_dqn(world, DQNConfig(episodes=None, iterations=50, check_learning=False), seed=0)  # compile, warm up
start = time.perf_counter()
train_dqn(world, DQNConfig(episodes=None, iterations=updates, check_learning=False), seed=0)
print(time.perf_counter() - start)
"""


def old_seconds(worktree: Path, updates: int) -> float:
    """Seconds of one old-path run of `updates` updates, in a subprocess on the old code."""
    done = subprocess.run([sys.executable, "-c", OLD_SNIPPET, str(updates)], capture_output=True, text=True, check=True,
                          env={"PYTHONPATH": str(worktree / "src"), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    return float(done.stdout.strip().splitlines()[-1])


def new_seconds(hidden: tuple[int, ...], seeds: int, updates: int, device: str) -> float:
    world = as_world(GridNavConfig(obs_mode="egocentric"))
    config = DQNConfig(episodes=None, iterations=updates, hidden=hidden, replay_ratio=2.0,
                       check_learning=False)
    start = time.perf_counter()
    train_dqn_group(world, config, [Member(seed) for seed in range(seeds)], device)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--json", metavar="OUT")
    args = parser.parse_args()
    torch.set_num_threads(1)
    new_seconds((64, 64), 1, 50, args.device)  # compile the kernels, warm up
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as folder:
        worktree = Path(folder) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree), OLD_COMMIT],
                       capture_output=True, check=True)
        try:
            for _ in range(args.repeats):
                times.setdefault("old path: 256-256, 1 seed", []).append(old_seconds(worktree, args.updates))
                for hidden, seeds in NEW_CASES:
                    name = f"today: {'-'.join(map(str, hidden))}, {seeds} seed{'s' if seeds > 1 else ''}"
                    times.setdefault(name, []).append(new_seconds(hidden, seeds, args.updates, args.device) / seeds)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(worktree)],
                           capture_output=True)
    per_update = {name: 1e3 * statistics.median(values) / args.updates for name, values in times.items()}
    old = per_update["old path: 256-256, 1 seed"]
    print(f"DQN training, ms per seed per update (median of {args.repeats}; {args.updates} updates a run; "
          f"device {args.device}, one torch thread)")
    for name, value in per_update.items():
        print(f"  {name:34s} {value:7.3f} ms   {old / value:5.2f}x the old path")
    if args.json:
        Path(args.json).write_text(json.dumps({"updates": args.updates, "repeats": args.repeats, "device": args.device,
                                               "ms_per_seed_update": per_update}, indent=2) + "\n")


if __name__ == "__main__":
    main()
