"""`benchmarks/pair_runs.py` pairs a policy of one `rilnav compare` run with a policy of another on the maps both
keep: a learner (`results`) or one of RIL's parts (`ablations`)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "pair_runs.py"
MAPS = 40


def _outcomes(successes: int) -> dict:
    """One seed's per-map outcomes: the first `successes` maps reached, the others collided."""
    success = "1" * successes + "0" * (MAPS - successes)
    collided = "0" * successes + "1" * (MAPS - successes)
    return {"success": success, "collided": collided, "truncated": "0" * MAPS,
            "returns": [0.9] * successes + [-1.0] * (MAPS - successes), "steps": [5] * MAPS}


def _document(policies: dict[str, list[int]], ablations: tuple[str, ...]) -> dict:
    """A compare.json with the fields the script reads: per-seed outcomes, the config, each policy's mean."""
    seeds = len(next(iter(policies.values())))
    means = {name: {"success_rate": {"mean": sum(counts) / (MAPS * seeds)}} for name, counts in policies.items()}
    return {"config": {"world": {"name": "default"}, "compare": {"episodes": 1000, "test_maps": MAPS}},
            "per_seed": [{"seed": seed,
                          "outcomes": {name: _outcomes(counts[seed]) for name, counts in policies.items()}}
                         for seed in range(seeds)],
            "results": {name: mean for name, mean in means.items() if name not in ablations},
            "ablations": {name: mean for name, mean in means.items() if name in ablations}}


def test_a_part_of_ril_pairs_with_a_learner_of_another_run(tmp_path):
    first = tmp_path / "guided" / "compare.json"
    second = tmp_path / "paper" / "compare.json"
    for path, document in ((first, _document({"rl": [30, 31, 30], "ril_rl_part": [38, 39, 38]}, ("ril_rl_part",))),
                           (second, _document({"rl": [30, 31, 30]}, ()))):
        path.parent.mkdir()
        path.write_text(json.dumps(document))
    done = subprocess.run([sys.executable, str(SCRIPT), f"{first}:ril_rl_part", f"{second}:rl"],
                          capture_output=True, text=True, check=True)
    assert ("ril_rl_part (1000 episodes, guided) (success 0.958) vs rl (1000 episodes, paper) (success 0.758)"
            in done.stdout)
    assert "success_rate: better, +0.200" in done.stdout


def test_a_policy_neither_run_has_is_named_in_one_line(tmp_path):
    path = tmp_path / "run" / "compare.json"
    path.parent.mkdir()
    path.write_text(json.dumps(_document({"rl": [30, 31]}, ())))
    done = subprocess.run([sys.executable, str(SCRIPT), f"{path}:ril_rl_part", f"{path}:rl"],
                          capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.strip().endswith("has no 'ril_rl_part' (it has rl)")
