"""RIL end to end (paper Alg. 4): train RL and IL on training maps, evaluate and fine-tune them on validation
maps, fit the gate there, and hand back the integrated policy (evaluated on the test maps by the caller).

Two variants:
- "paper": RL (DQN) and IL (BC) are trained apart, as in the paper.
- "guided": IL is trained first and guides RL's training: with a decaying probability the IL policy picks the
  behaviour action, and the expert's demonstrations seed the replay buffer (the abstract's "IL ... with the
  inclusion of guidance").
Fine-tuning on validation maps, in both: RL gets more Q-updates on validation interaction; IL is trained
further on the states the integrated policy visits there, labelled by the expert (DAgger).
Validation maps are split by purpose (RL fine-tuning, DAgger, gate fitting, model selection: the blocks of
`rilnav.agents.base.validation_maps`), so no map serves two of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.entry import Algorithm, LearnerConfig, Role, TrainRequest
from rilnav.agents.base.needs import TRANSITION_BYTES, heaviest, networks_need, played_need, typical_steps, widest
from rilnav.agents.base.networks import PolicyNetwork, QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy, hidden_in, load_as
from rilnav.agents.base.validation_maps import DAGGER, FINE_TUNE, GATE_FIT, SELECTION
from rilnav.agents.bc.bc import BCConfig, bc_needs, train_bc
from rilnav.agents.bc.dagger import aggregate, copied_network, visited_states
from rilnav.agents.dqn.config import dqn_needs
from rilnav.agents.dqn.dqn import DQNConfig, DQNRun, Guidance, TrainingLog, train_dqn
from rilnav.agents.integration.gate import Gate, IntegratedPolicy, gate_for
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_fit import train_gate
from rilnav.checks import require_ints, require_numbers
from rilnav.demos import Demonstrations
from rilnav.evaluate import run_episodes
from rilnav.memory import Need
from rilnav.worlds import World

VARIANTS = ("paper", "guided")
DEFAULT_VARIANT = "paper"
DQN_PHASE = "rl"
"""The phase (`on_phase`) in which RIL's DQN trains: the one a training checkpoint can stop and resume."""


@dataclass(frozen=True)
class RILConfig(LearnerConfig):
    """RIL hyper-parameters (with those of its RL, IL and gate parts); invalid values raise `ValueError`."""

    variant: str = DEFAULT_VARIANT
    """"paper" (RL and IL trained apart) or "guided" (IL guides RL's exploration; demos seed its replay)."""
    dqn: DQNConfig = field(default_factory=DQNConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    gate: GateConfig = field(default_factory=GateConfig)
    fine_tune_episodes: int = 100
    """RL fine-tuning: episodes of interaction on validation maps (0: none)."""
    fine_tune_epsilon: float = 0.05
    """Exploration while RL fine-tunes."""
    fine_tune_learning_rate: float = 1e-4
    """Adam step size while RL fine-tunes (a tenth of training's: a fresh, small replay buffer)."""
    dagger_rounds: int = 2
    """IL fine-tuning: rounds of DAgger on validation maps (0: none)."""
    dagger_maps: int = 500
    """Validation maps the integrated policy plays in each DAgger round."""
    guide_start: float = 0.5
    """Guided variant: probability that IL picks the behaviour action at the start of RL training."""
    guide_decay_steps: int = 5_000
    """Guided variant: transitions over which that probability falls linearly to zero."""

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant={self.variant!r} is unknown: allowed {' or '.join(map(repr, VARIANTS))}")
        require_ints(self, ("fine_tune_episodes", "dagger_rounds"), low=0)
        require_ints(self, ("dagger_maps", "guide_decay_steps"))
        require_numbers(self, ("fine_tune_learning_rate",), 0, 1, low_open=True)
        require_numbers(self, ("fine_tune_epsilon", "guide_start"), 0, 1)
        if self.fine_tune_episodes and self.dqn.num_envs > FINE_TUNE.size:
            raise ValueError(f"dqn.num_envs={self.dqn.num_envs} is too large for RIL's fine-tuning: it plays on "
                             f"{FINE_TUNE.size} validation maps at most (fine_tune_episodes=0 skips it)")
        if self.dagger_rounds * self.dagger_maps > DAGGER.size:
            raise ValueError(f"dagger_rounds={self.dagger_rounds} x dagger_maps={self.dagger_maps} is too large: "
                             f"DAgger has {DAGGER.size} validation maps in all")
        GATE_FIT.check(self.gate.train_maps, "gate.train_maps")
        SELECTION.check(self.gate.selection_maps, "gate.selection_maps")

    def with_budgets(self, episodes: int | None, iterations: int | None) -> RILConfig:
        """This config with these budgets on its RL part."""
        return replace(self, dqn=self.dqn.with_budgets(episodes, iterations))

    def unchecked(self) -> RILConfig:
        """This config with its DQN's and BC's learning checks off."""
        return replace(self, dqn=self.dqn.unchecked(), bc=self.bc.unchecked())

    @property
    def run_dqn(self) -> DQNConfig:
        return self.dqn

    @classmethod
    def matched(cls, ril: RILConfig) -> RILConfig:
        return ril

    def needs(self, world: World, transitions: int) -> list[Need]:
        """The networks it keeps, plus its largest phase (RL training, fine-tuning, BC, DAgger, the gate's fit,
        the selection maps)."""
        obs, steps, gate = world.observation_bytes, typical_steps(world), self.gate
        hidden = widest(self.dqn.hidden, self.bc.hidden)
        dagger_rows = transitions + self.dagger_rounds * self.dagger_maps * steps
        phases = [dqn_needs(world, self.dqn, prefill=transitions if self.variant == "guided" else 0),
                  bc_needs(world, self.bc, transitions),
                  [*played_need(world, self.dagger_maps, 2, "dagger_maps", hidden),
                   Need("DAgger's labelled states", 3 * dagger_rows * (obs + TRANSITION_BYTES),
                        "dagger_rounds, dagger_maps")],
                  gate.needs(world, steps, self.dqn.hidden[-1] + self.bc.hidden[-1]),
                  played_need(world, gate.selection_maps, 2, "gate.selection_maps", hidden)]
        if self.fine_tune_episodes:  # (its replay buffer holds what the fine-tuning episodes collect)
            phases.append(dqn_needs(world, fine_tuning(self)))
        return [networks_need(world, 2, "the trained parts' networks", hidden), *heaviest(*phases)]

    @classmethod
    def from_dict(cls, data: dict) -> RILConfig:
        """Inverse of `to_dict` (raises `ValueError`/`TypeError` on unknown or bad fields)."""
        parts = {"dqn": DQNConfig, "bc": BCConfig, "gate": GateConfig}
        return cls(**{key: parts[key](**value) if key in parts else value for key, value in data.items()})


@dataclass
class RILLog:
    """What RIL did: its parts' training figures and the validation scores before and after fine-tuning."""

    rl: dict = field(default_factory=dict)
    il: dict = field(default_factory=dict)
    validation_before: dict[str, dict] = field(default_factory=dict)
    fine_tune: dict = field(default_factory=dict)
    dagger_transitions: list[int] = field(default_factory=list)
    gate: dict = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RILParts:
    """The trained pieces (the RL and IL policies as given by the caller's policy factory, and the gate)."""

    rl: object
    il: object
    gate: Gate


def fine_tuning(config: RILConfig) -> DQNConfig:
    """The DQN config of RIL's RL fine-tuning on validation maps."""
    return replace(config.dqn, episodes=config.fine_tune_episodes, iterations=None, env_steps=None,
                   exploration_fraction=None, epsilon_start=config.fine_tune_epsilon,
                   epsilon_end=config.fine_tune_epsilon,
                   learning_rate=config.fine_tune_learning_rate,
                   learning_starts=min(config.dqn.learning_starts, 500))


def train_ril(world: World, config: RILConfig, demos: Demonstrations, seed: int,
              make_rl: Callable[[torch.nn.Module], object], make_il: Callable[[torch.nn.Module], object],
              device: str | torch.device = "cpu", rl: object | None = None, il: object | None = None,
              callback: Callable[[TrainingLog], bool | None] | None = None, *,
              on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
              on_phase: Callable[[str], None] | None = None) -> tuple[RILParts, RILLog]:
    """Algorithm 4 up to the test evaluation; returns the fine-tuned RL and IL policies, the gate and a log.

    `make_rl(q_network)` / `make_il(policy_network)` wrap networks as policies with `scores`, `features` and
    `act`. `rl` / `il`: already trained parts to start from (e.g. the baselines trained with the same budgets;
    "paper" variant only for `rl`, since the guided variant trains RL differently). They are not modified.
    `on_step` / `run`: checkpoint hooks of the RL part's training (see `train_dqn`). `on_phase(name)` is called
    as each phase starts: "il", `DQN_PHASE` ("rl"), "validation", "rl_fine_tune", "il_dagger", "gate".
    """
    phase = on_phase or (lambda name: None)
    if config.dagger_rounds:
        world.require_expert("RIL's DAgger rounds (dagger_rounds=0 skips them)")
    if config.variant == "guided" and rl is not None:
        raise ValueError("the guided variant trains its own RL part; do not pass a trained one")
    device = torch.device(device)
    log, clock = RILLog(), time.perf_counter()
    phase("il")
    if il is None:
        il_network, bc_log = train_bc(demos, config.bc, seed=seed, device=device)
        il = make_il(il_network)
        log.il = {"validation_accuracy": max(bc_log.validation_accuracy, default=float("nan")),
                  "epochs": len(bc_log.train_loss)}
    log.seconds["il"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase(DQN_PHASE)
    if rl is None:
        guidance = None
        if config.variant == "guided":
            guidance = Guidance(il, config.guide_start, config.guide_decay_steps, prefill=demos.transitions())
        q_network, dqn_log = train_dqn(world, config.dqn, seed=seed, device=device, callback=callback,
                                       guidance=guidance, on_step=on_step, run=run)
        rl = make_rl(q_network)
        log.rl = asdict(dqn_log)
    log.seconds["rl"] = time.perf_counter() - clock

    phase("validation")
    selection = SELECTION.maps(world, seed, config.gate.selection_maps)
    log.validation_before = {name: run_episodes(part, world, selection).summary().to_dict()
                             for name, part in (("rl", rl), ("il", il))}

    clock = time.perf_counter()
    phase("rl_fine_tune")
    if config.fine_tune_episodes:
        fine = fine_tuning(config)
        q_network, fine_log = train_dqn(world, fine, seed=seed, device=device, q_net=rl.network,
                                        map_seeds=FINE_TUNE.maps(world, seed, fine.num_envs))
        tuned = make_rl(q_network)
        after = run_episodes(tuned, world, selection).summary().to_dict()
        kept = after["average_reward"] > log.validation_before["rl"]["average_reward"]
        log.fine_tune = {**asdict(fine_log), "validation": after, "kept": kept}
        if kept:  # model selection on validation maps: fine-tuning that does not help is dropped
            rl = tuned
    log.seconds["rl_fine_tune"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase("il_dagger")
    gate = gate_for(rl, il, config.gate.hidden).to(device)
    il = _dagger(world, config, demos, seed, rl, il, gate, make_il, device, log)
    log.seconds["il_dagger"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase("gate")
    integrated = IntegratedPolicy(rl, il, gate, config.gate.temperature)
    gate_log = train_gate(integrated, world, GATE_FIT.maps(world, seed, config.gate.train_maps), selection,
                          config.gate, seed=seed)
    log.gate = asdict(gate_log)
    log.seconds["gate"] = time.perf_counter() - clock
    return RILParts(rl, il, gate), log


def train_ril_policy(world: World, ril: RILConfig, demos: Demonstrations, seed: int,
                     device: torch.device, callback: Callable[[TrainingLog], bool | None] | None = None,
                     rl: object | None = None, il: object | None = None, *,
                     on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
                     on_phase: Callable[[str], None] | None = None, policy_type: type | None = None):
    """RIL (Alg. 4) as a saveable `RILPolicy` (or `policy_type`, a subclass); `rl`/`il` reuse already trained
    baselines as its starting parts. `on_step`, `run`, `on_phase`: checkpoint hooks (see `train_ril`)."""
    def make_rl(network: torch.nn.Module) -> DQNPolicy:
        return DQNPolicy(network, world, ril.dqn.to_dict(), seed, device=device)

    def make_il(network: torch.nn.Module) -> BCPolicy:
        return BCPolicy(network, world, ril.bc.to_dict(), seed, device=device)

    parts, log = train_ril(world, ril, demos, seed, make_rl, make_il, device=device, rl=rl, il=il,
                           callback=callback, on_step=on_step, run=run, on_phase=on_phase)
    metrics = {"variant": ril.variant, "demonstrations": demos.n_episodes, "seconds": log.seconds,
               "rl": log.rl,
               "fine_tune": log.fine_tune, "dagger_transitions": log.dagger_transitions,
               "validation_before": log.validation_before,
               "validation_after": log.gate["references"],
               "gate_training": {key: log.gate[key] for key in ("method", "mean_return", "best_return",
                                                                 "selection_return", "kept", "kept_round",
                                                                 "rounds", "seconds")}}
    return (policy_type or RILPolicy)(parts.rl, parts.il, parts.gate, world, ril.to_dict(), seed, metrics)


def _dagger(world: World, config: RILConfig, demos: Demonstrations, seed: int, rl: object, il: object,
            gate: Gate, make_il: Callable[[torch.nn.Module], object], device: torch.device, log: RILLog) -> object:
    """DAgger on validation maps (`dagger.aggregate`): the integrated policy (untrained gate, w = 0.5) plays, the
    expert labels the states it visits, and IL trains further on the demonstrations plus every label so far."""
    if not config.dagger_rounds:
        return il
    network = copied_network(il.network, world, device)
    il = make_il(network)
    expert = world.require_expert("RIL's DAgger rounds")

    def label_round(round_: int):
        maps = DAGGER.maps(world, seed, config.dagger_maps, skip=round_ * config.dagger_maps)
        return visited_states(IntegratedPolicy(rl, il, gate, config.gate.temperature), expert, world, maps)

    log.dagger_transitions += aggregate(network, demos, config.bc, seed, device, world, label_round,
                                        config.dagger_rounds)
    return il


def train(request: TrainRequest) -> RILPolicy:
    """The registry's train function: a `RILPolicy`."""
    config = request.algo_config
    rl = request.parts.get("rl") if config.variant == "paper" else None  # the guided variant trains its own
    return train_ril_policy(request.world, config, request.demos, request.seed, request.device,
                            callback=request.callback, rl=rl, il=request.parts.get("il"), on_step=request.on_step,
                            run=request.run, on_phase=request.on_phase)


class RILPolicy(IntegratedPolicy):
    """The RIL policy (RL and IL policies mixed by the gate) with save/load: one run directory holds all three."""

    algo = "ril"
    networks = 2

    def __init__(self, rl: DQNPolicy, il: BCPolicy, gate: Gate, world: World, algo_config: dict, seed: int,
                 metrics: dict | None = None) -> None:
        super().__init__(rl, il, gate.eval(), float(algo_config["gate"]["temperature"]))
        self.world, self.algo_config, self.seed, self.metrics = world, algo_config, seed, metrics or {}

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> RILPolicy:
        return load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> RILPolicy:
        config = meta["algo_config"]
        temperature = (config.get("gate") or {}).get("temperature") if isinstance(config, dict) else None
        if not isinstance(temperature, (int, float)) or isinstance(temperature, bool) or not temperature > 0:
            raise runs.CheckpointError(f"{where.parent / runs.CONFIG_FILE}: algo_config.gate.temperature "
                                       f"missing or not a positive number")
        q_network = QNetwork(world, hidden_in(tensors, "rl"))
        policy_network = PolicyNetwork(world, hidden_in(tensors, "il"))
        try:  # (the gate config's own rule; absent in runs made before the MLP gate: the linear gate)
            hidden = GateConfig(hidden=(config.get("gate") or {}).get("hidden", ())).hidden
        except ValueError as error:
            raise runs.CheckpointError(f"{where.parent / runs.CONFIG_FILE}: algo_config.gate.{error}") from None
        gate = Gate(q_network.encoder.out_features + policy_network.encoder.out_features, hidden)
        runs.load_state_dict_checked(q_network, tensors, "rl", where)
        runs.load_state_dict_checked(policy_network, tensors, "il", where)
        runs.load_state_dict_checked(gate, tensors, "gate", where)
        seed = meta["seed"]
        rl = DQNPolicy(q_network, world, config.get("dqn", {}), seed, device=device)
        il = BCPolicy(policy_network, world, config.get("bc", {}), seed, device=device)
        return cls(rl, il, gate.to(device), world, config, seed, metrics)

    def save(self, run_dir: str | Path) -> Path:
        tensors = {f"rl.{name}": t for name, t in self.rl.network.state_dict().items()}
        tensors |= {f"il.{name}": t for name, t in self.il.network.state_dict().items()}
        tensors |= {f"gate.{name}": t for name, t in self.gate.state_dict().items()}
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors, self.metrics)


ENTRY = Algorithm(name="ril", label="RIL", summary="RIL (paper Alg. 4): DQN + BC + the learned gate",
                  config_type=RILConfig, train=train, policy_type=RILPolicy, budgets=("episodes", "iterations"),
                  demonstrations=True, online=True, labels=True, options=("variant",), reuses=("rl", "il"),
                  sweep_axes=("episodes", "iterations", "demos"), role=Role.RIL)
