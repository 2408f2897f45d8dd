"""RIL over chosen parts: the paper's Algorithm 4 (`ril.train_ril`) with its RL part from any DQN-family learner
(DQN as in the paper, DQfD, SQIL) and its IL part BC or DAgger, so the integration can combine the strongest
parts instead of the paper's. The registry's `ril-dqfd` is RIL over DQfD and BC; `rl_part` and `il_part` choose
others (`--set rl_part=sqil`). The paper's `ril` is unchanged.

Each part is trained by its own learner's train function with its comparison config (`matched`: RIL's DQN and BC
settings and budgets), or reused from the same comparison; then validation, RL fine-tuning (plain DQN updates,
whatever the part), DAgger rounds on IL and the gate's fit run exactly as in RIL.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from rilnav.agents.base.entry import Algorithm, Role, TrainRequest
from rilnav.agents.base.needs import heaviest
from rilnav.agents.bc import bc, dagger
from rilnav.agents.dqn import dqfd, dqn, sqil
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.ril.ril import DQN_PHASE, RILConfig, RILPolicy, train_ril_policy
from rilnav.memory import Need
from rilnav.worlds import World

RL_PARTS: dict[str, Algorithm] = {entry.name: entry for entry in (dqn.ENTRY, dqfd.ENTRY, sqil.ENTRY)}
"""The learners RIL's RL part can come from: the DQN-family learners that need no other learner to train
(JSRL needs an IL guide, and RIL's own RL is the paper's DQN)."""
IL_PARTS: dict[str, Algorithm] = {entry.name: entry for entry in (bc.ENTRY, dagger.ENTRY)}
"""The learners RIL's IL part can come from."""


@dataclass(frozen=True)
class RILPartsConfig(RILConfig):
    """RIL's config, and which learners its RL and IL parts come from (registry names)."""

    rl_part: str = dqfd.ENTRY.name
    """The DQN-family learner whose policy is RIL's RL part (`RL_PARTS`)."""
    il_part: str = bc.ENTRY.name
    """The learner whose policy is RIL's IL part (`IL_PARTS`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, allowed, what in (("rl_part", RL_PARTS, "a DQN-family learner"),
                                    ("il_part", IL_PARTS, "an imitation learner")):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in allowed:
                raise ValueError(f"{name}={value!r} is not {what} RIL can use as its part: allowed "
                                 f"{', '.join(allowed)}")
        if self.variant == "guided" and self.rl_part != dqn.ENTRY.name:
            raise ValueError(f"variant='guided' trains RIL's own DQN with IL's guidance; it does not apply to "
                             f"rl_part={self.rl_part!r} (use variant='paper')")

    def part_configs(self) -> tuple[Any, Any]:
        """The RL and IL parts' own configs: their learners' comparison configs for these RIL settings."""
        return (RL_PARTS[self.rl_part].config_type.matched(self), IL_PARTS[self.il_part].config_type.matched(self))

    @property
    def run_dqn(self) -> DQNConfig:
        """The DQN run of its RL part (DQfD's has 10-step returns): what a training checkpoint holds."""
        return self.part_configs()[0].run_dqn if self.rl_part != dqn.ENTRY.name else self.dqn

    @classmethod
    def matched(cls, ril: RILConfig) -> RILPartsConfig:
        """In a comparison: RIL's settings (budgets, DQN, BC, gate, validation work), with this entry's parts."""
        return cls(**{f.name: getattr(ril, f.name) for f in fields(RILConfig)})

    def needs(self, world: World, transitions: int) -> list[Need]:
        """RIL's run, or its RL part's training where that holds more (DQfD's demonstration replay)."""
        rl_config, il_config = self.part_configs()
        parts = [need for need in (rl_config.needs(world, transitions), il_config.needs(world, transitions)) if need]
        return heaviest(super().needs(world, transitions), *parts)


def train(request: TrainRequest) -> RILPartsPolicy:
    """The registry's train function: the IL part, then the RL part (each reused from `parts` when the comparison
    trained it, else trained here by its learner), then RIL's validation, fine-tuning and gate."""
    config: RILPartsConfig = request.algo_config
    rl_config, il_config = config.part_configs()
    phase = request.on_phase or (lambda name: None)
    phase("il")
    il = request.parts.get(config.il_part)
    if il is None and config.il_part != bc.ENTRY.name:  # (BC: RIL trains it itself, as the paper's RIL does)
        il = _trained(IL_PARTS[config.il_part], request, il_config)
    phase(DQN_PHASE)
    rl = request.parts.get(config.rl_part)
    if rl is None and config.rl_part != dqn.ENTRY.name:  # (DQN: RIL trains it itself, guided or not)
        rl = _trained(RL_PARTS[config.rl_part], request, rl_config)
    return train_ril_policy(request.world, config, request.demos, request.seed, request.device,
                            callback=request.callback, rl=rl, il=il, on_step=request.on_step, run=request.run,
                            on_phase=request.on_phase, policy_type=RILPartsPolicy)


def _trained(entry: Algorithm, request: TrainRequest, config: Any) -> Any:
    """The part's policy from its own learner's train function, with the request's demonstrations, seed and (for
    an online part) its progress and checkpoint hooks; the parts it reuses from the comparison, where given."""
    parts = {name: part for name, part in request.parts.items() if name in entry.reuses}
    hooks = {name: getattr(request, name) if entry.online else None for name in ("callback", "on_step", "run")}
    return entry.train(replace(request, algo_config=config, parts=parts, on_phase=None, snapshots=None, **hooks))


class RILPartsPolicy(RILPolicy):
    """RIL over chosen parts: saved and loaded as RIL is (the parts are a Q-network and a policy network)."""

    algo = "ril-dqfd"


ENTRY = Algorithm(name="ril-dqfd", label="RIL over DQfD",
                  summary="RIL with its RL part from DQfD (`rl_part`: rl, dqfd or sqil) and its IL part BC "
                  "(`il_part`: il or dagger): validation, fine-tuning and the gate as in RIL",
                  config_type=RILPartsConfig, train=train, policy_type=RILPartsPolicy,
                  budgets=("episodes", "iterations"), demonstrations=True, online=True, labels=True,
                  reuses=(dqfd.ENTRY.name, bc.ENTRY.name), role=Role.INTEGRATION, by_default=False)
