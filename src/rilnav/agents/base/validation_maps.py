"""A training seed's validation maps, in blocks, one per purpose, so that no map serves two purposes: RIL's RL
fine-tuning, its DAgger rounds (and DAgger's), the gate's fit, model selection, the learning check and JSRL's
curriculum. Every block lies in the validation seed range (docs/environment.md, "Evaluation protocol"), so none
is a training or test map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rilnav.worlds import World


@dataclass(frozen=True)
class Block:
    """`size` validation maps starting `start` maps into a training seed's share of the validation range."""

    purpose: str
    start: int
    size: int = 100_000

    def maps(self, world: World, seed: int, n: int, skip: int = 0) -> np.ndarray:
        """`n` map seeds of this block for training seed `seed`, after its first `skip`."""
        if skip + n > self.size:
            raise ValueError(f"{skip + n} maps do not fit the {self.purpose} block of {self.size} validation maps")
        return world.seeds.validation(n, seed * world.seeds.dataset_stride + self.start + skip)

    def check(self, n: int, field: str) -> None:
        """Refuse a config asking this block for more maps than it holds, naming the field."""
        if n > self.size:
            raise ValueError(f"{field}={n} is too large: allowed 1..{self.size} (the {self.purpose} block of "
                             "validation maps)")


FINE_TUNE = Block("RL fine-tuning", 0)
DAGGER = Block("DAgger", 100_000)
GATE_FIT = Block("gate-fitting", 200_000)
SELECTION = Block("model-selection", 300_000)
LEARNING_CHECK = Block("learning-check", 400_000)
JSRL_CURRICULUM = Block("JSRL-curriculum", 500_000)
