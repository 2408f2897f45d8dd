"""The control for the crowding table of docs/results.md: does an integration take RL's action more often near
movers because of what it learned, or because of the mixture itself? RIL's parts with w fixed at 0.5 (no gate)
on the same first test maps as `compare` records them (`experiments.switching`), per seed of a saved comparison.

    python benchmarks/switching_control.py out/gate/rooms-blind     # (a `rilnav compare --out` folder)

Near movers RL's Q-values are peaked (one action collides), so the mixture's switch point falls and even a
constant w takes RL's action more often there; the learned integrations are judged against that.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from rilnav.agents.api import load
from rilnav.agents.integration.gate import IntegratedPolicy
from rilnav.agents.registry import integrations_with_parts
from rilnav.experiments.gate_study import ANALYSIS_MAPS
from rilnav.experiments.stats import summarise
from rilnav.experiments.switching import LEVELS, summary, switching


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a `rilnav compare --out` folder (its runs/seedK/ril)")
    parser.add_argument("--maps", type=int, default=ANALYSIS_MAPS, help="first test maps (compare's: 200)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for run in sorted((args.folder / "runs").glob("seed*/ril")):
        ril = load(run)
        even = IntegratedPolicy(ril.rl, ril.il, ril.gate, ril.temperature, fixed_weight=0.5)
        found = switching(even, ril.world, ril.world.seeds.test(args.maps))
        if found is None:
            raise SystemExit(f"{run}: not a GridNav world (no movers to count)")
        rows.append(found.to_dict())
        shares = " / ".join(f"{found.rl_share[level]:.2f}" if level in found.rl_share else "-" for level in LEVELS)
        print(f"{run.parent.name}: w = 0.5 takes RL's action at {shares} (0 / 1 / 2+ movers near), slope "
              f"{found.slope:+.3f}")
    table = summary(rows)
    shares = " / ".join(f"{table['rl_share'][level]['mean']:.2f}" for level in table["rl_share"])
    slope = table["slope"]
    print(f"over {len(rows)} seeds: {shares}; slope {slope['mean']:+.3f} [{slope['ci_low']:+.3f}, "
          f"{slope['ci_high']:+.3f}]")
    compared = args.folder / "compare.json"
    if compared.is_file():  # each integration's slope minus this control's, seed by seed
        document = json.loads(compared.read_text())
        for name, found in document.get("switching", {}).items():
            if name in integrations_with_parts():
                continue  # (its parts are not RIL's: this control is not its own)
            difference = summarise([a - b for a, b in zip(found["slope"]["per_seed"],
                                                         [row["slope"] for row in rows], strict=True)])
            print(f"{name}: slope minus w = 0.5's, per seed: {difference['mean']:+.3f} "
                  f"[{difference['ci_low']:+.3f}, {difference['ci_high']:+.3f}]")


if __name__ == "__main__":
    main()
