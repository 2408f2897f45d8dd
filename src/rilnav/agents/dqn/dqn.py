"""The RL module: DQN (paper Alg. 1, Eq. 1, with a deep network) on a world's vector env.

Double DQN targets with a target network, Huber loss, Adam, gradient clipping, a linear epsilon-greedy
schedule over a fixed number of env steps by default (so learning curves can be read off one run; or over a
share of an env-step budget, `exploration_fraction`), a NumPy replay buffer. Truncation is not termination: a
truncated transition bootstraps.
Experience comes from the world's vector env (GridNav's native `GridNavVectorEnv`; a `SyncVectorEnv` of any
other Gymnasium env) with Gymnasium's NEXT_STEP autoreset: the step after a done is the new episode's reset,
and that transition is not stored.
Budgets: `episodes` (finished training episodes) and `iterations` (gradient updates); training stops at
whichever is reached first.
Options for RIL (paper Alg. 4): continue from a trained network on other maps (fine-tuning on validation
maps), and `Guidance` (the guided variant: a guide policy picks some behaviour actions, with a decaying
probability, and demonstrations seed the replay buffer).

Seeds trained together: `train_dqn_group` trains several seeds' runs side by side, one batched forward and
backward pass for all of their networks (`learner`), each seed with its own envs, replay buffer, random
generator, target network, clipping and Adam state, so a seed's run is what it would be alone. `train_dqn` is a
group of one: there is one code path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.entry import Algorithm, Role, TrainRequest
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.learner import Learner, initial_network, make_learner
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.checks import require_ints, require_numbers
from rilnav.env.symmetry import Symmetries
from rilnav.policy import Policy
from rilnav.worlds import World


def epsilon_at(config: DQNConfig, transitions: int) -> float:
    """Linear decay from epsilon_start to epsilon_end over `config.decay_steps` transitions."""
    fraction = min(transitions / config.decay_steps, 1.0)
    return config.epsilon_start + fraction * (config.epsilon_end - config.epsilon_start)


@dataclass(frozen=True)
class Guidance:
    """Guided exploration: each behaviour action is `policy`'s with probability `start`, falling linearly to 0
    over `decay_steps` transitions (otherwise epsilon-greedy); `prefill` one-step transitions (obs, actions,
    rewards, next_obs, terminated), e.g. the expert's demonstrations, are put in the replay buffer first."""

    policy: Policy | None = None
    start: float = 0.5
    decay_steps: int = 5_000
    prefill: tuple[np.ndarray, ...] | None = None

    def __post_init__(self) -> None:
        require_numbers(self, ("start",), 0, 1)
        require_ints(self, ("decay_steps",))

    def probability(self, transitions: int) -> float:
        if self.policy is None:
            return 0.0
        return self.start * max(0.0, 1.0 - transitions / self.decay_steps)


@dataclass
class TrainingLog:
    """What a training run reports as it goes (and returns at the end)."""

    episodes: int = 0
    transitions: int = 0
    updates: int = 0
    successes: int = 0
    last_loss: float = float("nan")
    seconds: float = 0.0


AXES = ("episodes", "updates", "transitions")
"""What a `Snapshots` budget counts: finished episodes, gradient updates, or env transitions (`TrainingLog`)."""


@dataclass
class Snapshots:
    """Copies of the network taken during one run, for learning curves: for each budget in `at`, the network at
    the moment a run with that budget (`axis` "episodes", "updates" or "transitions": env steps) would have
    stopped, so a snapshot is bit-identical to training from scratch with that budget (no schedule depends on
    the total budget: a run with `exploration_fraction` is refused)."""

    axis: str
    at: tuple[int, ...]
    taken: dict[int, tuple[dict[str, torch.Tensor], TrainingLog]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise ValueError(f"axis={self.axis!r} is unknown: allowed {', '.join(map(repr, AXES))}")

    def observe(self, log: TrainingLog, network: Callable[[], nn.Module], seconds: float) -> None:
        """Take the copies due at this point of the run (`network()` gives the network as it is now)."""
        reached = getattr(log, self.axis)
        for budget in self.at:
            if budget not in self.taken and reached >= budget:
                state = {key: value.detach().clone() for key, value in network().state_dict().items()}
                self.taken[budget] = (state, replace(log, seconds=seconds))


def greedy_actions(network: nn.Module, obs: np.ndarray, device: torch.device) -> np.ndarray:
    """argmax_a Q(s, a) for a batch, in one forward pass."""
    with torch.no_grad():
        return network(torch.as_tensor(obs, device=device)).argmax(dim=1).cpu().numpy()



@dataclass
class DQNRun:
    """One seed's DQN training run between two collection steps, besides its networks (those are its group's
    `learner`, slot `index`). A training checkpoint saves it (`training_checkpoint`), and a run resumed from it
    continues exactly as the uninterrupted run would."""

    buffer: ReplayBuffer
    n_step: NStepReturns
    rng: np.random.Generator
    envs: Any
    """The world's vector env (a Gymnasium `VectorEnv`)."""
    obs: np.ndarray
    """The observations the next actions are chosen from."""
    resetting: np.ndarray
    """(num_envs,) bool: the env's next step is the reset after a done (not stored)."""
    log: TrainingLog
    update_credit: float = 0.0
    """Fractional gradient updates owed (replay_ratio * transitions so far - updates done)."""
    episode_steps: np.ndarray | None = None
    """(num_envs,) steps played so far in each env's current episode (JSRL's guide acts for the first ones)."""
    extra: dict = field(default_factory=dict)
    """An algorithm's own state between steps, JSON-ready (JSRL's horizon); checkpoints keep it."""
    seed: int = 0
    group: DQNGroup | None = None
    index: int = 0
    """Its slot in `group.learner`."""
    stopped: bool = False
    """Its callback said stop."""

    def __post_init__(self) -> None:
        if self.episode_steps is None:
            self.episode_steps = np.zeros(len(self.resetting), dtype=np.int64)

    @property
    def q_net(self) -> QNetwork:
        """A regular copy of this seed's online network as it is now."""
        return self.group.learner.network(self.index, self.group.world)

    @property
    def target_net(self) -> QNetwork:
        return self.group.learner.network(self.index, self.group.world, target=True)


@dataclass
class DQNGroup:
    """The runs of several seeds trained together, and their networks (`learner`, one slot per run)."""

    world: World
    config: DQNConfig
    learner: Learner
    runs: list[DQNRun]
    device: torch.device
    mirrors: Mirrors | None = None
    """The world's symmetries as tensors (made on the first augmented batch)."""

    def __post_init__(self) -> None:
        for index, run in enumerate(self.runs):
            run.group, run.index = self, index

    @property
    def size(self) -> int:
        return len(self.runs)


def start_run(world: World, config: DQNConfig, seed: int = 0, device: str | torch.device = "cpu",
              q_net: QNetwork | None = None, map_seeds: np.ndarray | None = None,
              prefill: tuple[np.ndarray, ...] | None = None, one_step: bool = False) -> DQNRun:
    """A fresh run of one seed (a group of one): networks, optimiser, replay buffer (with `prefill` transitions)
    and envs on their first maps. `one_step`: the buffer keeps each transition's 1-step target beside its n-step
    one (DQfD)."""
    return start_group(world, config, [seed], device, [q_net], [map_seeds], [prefill], one_step).runs[0]


def start_group(world: World, config: DQNConfig, seeds: list[int], device: str | torch.device = "cpu",
                q_nets: list[QNetwork | None] | None = None, map_seeds: list[np.ndarray | None] | None = None,
                prefills: list[tuple[np.ndarray, ...] | None] | None = None, one_step: bool = False) -> DQNGroup:
    """Fresh runs of `seeds`, trained together: each seed's networks made as alone (torch seeded with the seed),
    its own generator, replay buffer (with its `prefills` entry) and envs on its own first maps (its training
    maps, or its `map_seeds` entry)."""
    device = torch.device(device)
    count = len(seeds)
    q_nets, map_seeds, prefills = (list(x) if x is not None else [None] * count for x in (q_nets, map_seeds, prefills))
    networks = [initial_network(world, config.hidden, seed, start) for seed, start in zip(seeds, q_nets, strict=True)]
    runs = []
    for seed, maps, prefill in zip(seeds, map_seeds, prefills, strict=True):
        buffer = ReplayBuffer(config.buffer_size, world.observation_shape, world.observation_dtype, one_step)
        if prefill is not None:
            obs_, actions_, rewards_, next_obs_, terminated_ = prefill
            buffer.add(obs_, actions_, rewards_, next_obs_, np.where(terminated_, 0.0, config.gamma))
        # The world's vector env, NEXT_STEP autoreset: env i starts on training map train(...)[i] and plays its
        # next episodes; the step after a done only resets that env, and is not stored.
        envs = world.vector_env(config.num_envs)
        first = world.seeds.train(config.num_envs, seed) if maps is None else np.asarray(maps)[:config.num_envs]
        if len(first) != config.num_envs:
            raise ValueError(f"map_seeds has {len(first)} seeds, fewer than num_envs={config.num_envs}")
        obs, _ = envs.reset(seed=[int(s) for s in first])
        runs.append(DQNRun(buffer, NStepReturns(config.n_step, config.gamma, config.num_envs, one_step),
                           np.random.default_rng(seed), envs, obs, np.zeros(config.num_envs, dtype=np.bool_),
                           TrainingLog(), seed=seed))
    return DQNGroup(world, config, make_learner(networks, config.learning_rate, device), runs, device)


@dataclass
class Member:
    """One seed's part in `train_dqn_group`: what `train_dqn` takes for a run of its own."""

    seed: int = 0
    q_net: QNetwork | None = None
    map_seeds: np.ndarray | None = None
    guidance: Guidance | None = None
    snapshots: Snapshots | None = None
    callback: Callable[[TrainingLog], bool | None] | None = None
    on_step: Callable[[DQNRun], None] | None = None
    behaviour: Behaviour | None = None


def train_dqn(world: World, config: DQNConfig, seed: int = 0, device: str | torch.device = "cpu",
              callback: Callable[[TrainingLog], bool | None] | None = None, *, q_net: QNetwork | None = None,
              map_seeds: np.ndarray | None = None, guidance: Guidance | None = None,
              snapshots: Snapshots | None = None, run: DQNRun | None = None,
              on_step: Callable[[DQNRun], None] | None = None, update: Update | None = None,
              behaviour: Behaviour | None = None) -> tuple[QNetwork, TrainingLog]:
    """Train a Q-network on training maps of dataset `seed`; returns it and the log (a group of one:
    `train_dqn_group`).

    `callback(log)` is called after every collected batch of steps; returning False stops training.
    `q_net`: go on training this network (a copy; the argument is left as it is). `map_seeds`: the envs'
    seeds instead of the training maps (e.g. validation maps). `guidance`: see `Guidance`. `snapshots`: filled
    with the network at each budget on the way (a learning curve from one run). `run`: continue this run (e.g.
    restored from a checkpoint) instead of starting one. `on_step(run)`: called after every collected batch,
    before `callback`, with the run's state (to write checkpoints).
    Hooks of the algorithms built on this loop: `update(group, active, symmetries)` does one gradient step of
    the active seeds and returns their losses (default `dqn_update`: Double DQN on the replay buffer; DQfD and
    SQIL add demonstrations); `behaviour(run, actions)` may replace the epsilon-greedy actions in place (JSRL's
    guide).
    """
    member = Member(seed, q_net, map_seeds, guidance, snapshots, callback, on_step, behaviour)
    group = run.group if run is not None else None
    return train_dqn_group(world, config, [member], device, group=group, update=update)[0]


def train_dqn_group(world: World, config: DQNConfig, members: list[Member], device: str | torch.device = "cpu", *,
                    group: DQNGroup | None = None, update: Update | None = None,
                    prefill: bool = False, one_step: bool = False) -> list[tuple[QNetwork, TrainingLog]]:
    """Train the members' seeds together (or go on with `group`, e.g. restored from a checkpoint); returns each
    seed's Q-network and log. Every seed plays its own envs and keeps its own generator, buffer, networks and
    optimiser state, so each result is the one that seed would get alone."""
    device = torch.device(device)
    if group is None:
        prefills = [member.guidance.prefill if member.guidance is not None else None for member in members]
        group = start_group(world, config, [m.seed for m in members], device, [m.q_net for m in members],
                            [m.map_seeds for m in members], prefills, one_step)
    run_group(group, members, update)
    return [(group.learner.network(index, world), run.log) for index, run in enumerate(group.runs)]


def run_group(group: DQNGroup, members: list[Member], update: Update | None = None) -> None:
    """Collect and learn until every run of the group has reached its budget (or its callback said stop)."""
    config, world, device = group.config, group.world, group.device
    if config.exploration_fraction is not None and any(member.snapshots is not None for member in members):
        raise ValueError("snapshots need a schedule that does not depend on the total budget: exploration_fraction "
                         "does, so a snapshot would not be the run stopped there (use epsilon_decay_steps)")
    update = update or partial(dqn_update, config=config)
    symmetries = world.symmetries() if config.augment else None
    guidances = [member.guidance or Guidance() for member in members]
    n_actions = world.n_actions
    runs = group.runs
    clock = Clock(group)
    while True:
        playing = [not run.stopped and not finished_budget(config, run.log) for run in runs]
        if not any(playing):
            break
        with torch.no_grad():
            greedy = group.learner.online(torch.as_tensor(np.stack([run.obs for run in runs]), device=device))
            greedy = greedy.argmax(dim=2).cpu().numpy()
        for index in np.flatnonzero(playing):
            _collect(runs[index], greedy[index], config, guidances[index], members[index].behaviour, n_actions)
        _learn(group, np.asarray(playing), update, symmetries, members, clock)
        for index in np.flatnonzero(playing):
            run, member = runs[index], members[index]
            run.log.seconds = clock.seconds(index)
            if member.snapshots is not None and member.snapshots.axis in ("episodes", "transitions"):
                member.snapshots.observe(run.log, lambda: run.q_net, run.log.seconds)
            if member.on_step is not None:
                member.on_step(run)
            if member.callback is not None and member.callback(run.log) is False:
                run.stopped = True


def _collect(run: DQNRun, actions: np.ndarray, config: DQNConfig, guidance: Guidance, behaviour: Behaviour | None,
             n_actions: int) -> None:
    """One step of a run's envs: epsilon-greedy (or guided, or the hook's) actions, and the transitions stored."""
    log = run.log
    actions = actions.copy()
    epsilon = epsilon_at(config, log.transitions)
    explore = run.rng.random(config.num_envs) < epsilon
    actions[explore] = run.rng.integers(0, n_actions, size=int(explore.sum()))
    guide_probability = guidance.probability(log.transitions)
    if guide_probability > 0:  # no draw otherwise: unguided runs keep their random stream
        guided = run.rng.random(config.num_envs) < guide_probability
        actions[guided] = np.asarray(guidance.policy.act(run.obs))[guided]
    if behaviour is not None:
        behaviour(run, actions)
    real = step_and_store(run, actions)
    run.episode_steps = np.where(real, run.episode_steps + 1, 0)  # a reset step starts the next episode


def step_and_store(run: Any, actions: np.ndarray) -> np.ndarray:
    """Step a run's vector env (`run.envs`, NEXT_STEP autoreset) with `actions`, push the real steps (not the
    reset after a done) through `run.n_step` into `run.buffer`, count them in `run.log`, and move `run.obs` and
    `run.resetting` on; returns which envs took a real step. Any run with those fields (a DQN run, a critic's)."""
    log = run.log
    next_obs, rewards, terminated, truncated, info = run.envs.step(actions)
    real = ~run.resetting
    done = (terminated | truncated) & real
    finished = run.n_step.push(run.obs[real], actions[real], rewards[real], next_obs[real], terminated[real],
                               done[real], np.flatnonzero(real))
    if finished is not None:
        run.buffer.add(*finished)
    log.transitions += int(real.sum())
    log.episodes += int(done.sum())
    if "success" in info:  # (absent from a SyncVectorEnv's info when every env was resetting)
        log.successes += int(np.asarray(info["success"])[real].sum())
    run.resetting = done
    run.obs = next_obs
    return real


class Clock:
    """Each run's training seconds: its own seconds so far (a resumed run's) plus its share of the group's wall time
    since the start (the seeds trained together share it equally)."""

    def __init__(self, group: DQNGroup) -> None:
        self.start, self.size = time.perf_counter(), group.size
        self.before = [run.log.seconds for run in group.runs]

    def seconds(self, index: int) -> float:
        return self.before[index] + (time.perf_counter() - self.start) / self.size


def _learn(group: DQNGroup, playing: np.ndarray, update: Update, symmetries: Symmetries | None,
           members: list[Member], clock: Clock) -> None:
    """The gradient updates this step owes each playing run (`replay_ratio` per env, once its buffer holds
    `learning_starts` transitions), all runs' updates of one round in one batched step."""
    config = group.config
    runs = group.runs
    learning = np.array([playing[i] and runs[i].buffer.size >= config.learning_starts for i in range(group.size)])
    for index in np.flatnonzero(learning):
        runs[index].update_credit += config.replay_ratio * config.num_envs
    capped = np.zeros(group.size, dtype=np.bool_)  # reached the update budget in this step
    while True:
        active = learning & ~capped & np.array([run.update_credit >= 1.0 for run in runs])
        if not active.any():
            break
        losses = update(group, active, symmetries)
        hard = np.zeros(group.size, dtype=np.bool_)
        for index in np.flatnonzero(active):
            run = runs[index]
            run.update_credit -= 1.0
            run.log.last_loss = float(losses[index])
            run.log.updates += 1
            hard[index] = config.target_tau is None and run.log.updates % config.target_update_interval == 0
            snapshots = members[index].snapshots
            if snapshots is not None and snapshots.axis == "updates":
                snapshots.observe(run.log, lambda run=run: run.q_net, clock.seconds(index))
            if config.iterations is not None and run.log.updates >= config.iterations:
                capped[index] = True
        if config.target_tau is not None:
            group.learner.soften_target(active, config.target_tau)
        elif hard.any():
            group.learner.copy_to_target(hard)


def update_target(group: DQNGroup, config: DQNConfig, updates: np.ndarray, active: np.ndarray) -> None:
    """After gradient update number `updates[i]` of each active seed i: a soft (Polyak) step of its target network,
    or every `target_update_interval` updates a hard copy of its online network."""
    if config.target_tau is not None:
        group.learner.soften_target(active, config.target_tau)
        return
    hard = active & (np.asarray(updates) % config.target_update_interval == 0)
    if hard.any():
        group.learner.copy_to_target(hard)


def dqn_metrics(log: TrainingLog) -> dict:
    """The training figures a DQN run directory's metrics.json holds."""
    return {"episodes": log.episodes, "transitions": log.transitions, "updates": log.updates,
            "training_success_rate": log.successes / max(log.episodes, 1), "final_loss": log.last_loss,
            "seconds": log.seconds}


def train(request: TrainRequest) -> DQNPolicy:
    """The registry's train function: a `DQNPolicy` trained from interaction (a group of one: `train_group`)."""
    return train_group([request])[0]


def train_group(requests: list[TrainRequest]) -> list[DQNPolicy]:
    """The registry's group train function: the requests' seeds (one world, one config) trained together."""
    first = requests[0]
    config = first.algo_config
    members = [Member(r.seed, callback=r.callback, on_step=r.on_step, snapshots=r.snapshots) for r in requests]
    group = first.run.group if first.run is not None else None
    trained = train_dqn_group(first.world, config, members, first.device, group=group)
    policies = []
    for request, (network, log) in zip(requests, trained, strict=True):
        policy = DQNPolicy(network, request.world, config.to_dict(), request.seed, dqn_metrics(log),
                           device=request.device)
        if config.check_learning:
            check_beats_random(policy, request.world, request.seed, f"DQN ({log.episodes} episodes, {log.updates} "
                               "updates)", "train longer (episodes, iterations) or change the learning rate")
        policies.append(policy)
    return policies


def finished_budget(config: DQNConfig, log: TrainingLog) -> bool:
    """Whether the run has reached its episode, update or env-step budget."""
    return ((config.episodes is not None and log.episodes >= config.episodes)
            or (config.iterations is not None and log.updates >= config.iterations)
            or (config.env_steps is not None and log.transitions >= config.env_steps))


Update = Callable[[DQNGroup, np.ndarray, Symmetries | None], np.ndarray]
"""One gradient step of a group's active seeds (a (S,) bool mask); returns each seed's loss (entries of inactive
seeds are meaningless)."""
Behaviour = Callable[[DQNRun, np.ndarray], None]
"""Changes a run's behaviour actions (chosen from `run.obs`) in place before they are played."""


class Mirrors:
    """A world's mirror symmetries as tensors, applied to a whole group's batch at once: each row's observation
    columns gathered into the row's frame (`which`), its action mapped alike (the same result as
    `Symmetries.apply` row by row)."""

    def __init__(self, symmetries: Symmetries, device: torch.device) -> None:
        self.count = len(symmetries.actions)
        self.source = torch.as_tensor(symmetries.source, device=device)
        self.sign = None if symmetries.sign is None else torch.as_tensor(symmetries.sign, device=device)
        self.actions = torch.as_tensor(symmetries.actions, device=device)

    def apply(self, batch: tuple[torch.Tensor, ...], which: torch.Tensor, observation_columns: tuple[int, ...]
              ) -> tuple[torch.Tensor, ...]:
        """`batch` (obs and actions first, (S, B, ...)) in the rows' frames: column 0, the actions, and every
        column in `observation_columns`. (`index_select` rather than advanced indexing: several times faster.)"""
        rows = which.reshape(-1)
        shape = (*which.shape, self.source.shape[1])
        source = self.source.index_select(0, rows).view(shape)
        sign = None if self.sign is None else self.sign.index_select(0, rows).view(shape)
        columns = list(batch)
        actions = self.actions.shape[1]
        columns[1] = self.actions.reshape(-1).index_select(0, rows * actions + batch[1].reshape(-1)).view(which.shape)
        for index in (0, *observation_columns):
            obs = batch[index]
            moved = obs.reshape(shape).gather(2, source)
            columns[index] = (moved if sign is None else moved * sign).reshape(obs.shape)
        return tuple(columns)


def stacked(group: DQNGroup, active: np.ndarray, sample: Callable[[DQNRun], tuple[np.ndarray, ...]],
            symmetries: Symmetries | None = None, observation_columns: tuple[int, ...] = (3,)
            ) -> tuple[torch.Tensor, ...]:
    """Each active run's batch (`sample(run)`, drawn from that run's own generator) stacked on a seed axis, as
    tensors: (S, B, ...) columns; an inactive run's rows are zeros (its loss is not used). With `symmetries`, each
    row is then put in a random mirrored frame of the map (drawn from its run's generator after the batch): the
    action, column 0 and the other `observation_columns` in the same frame."""
    batches, frames = {}, {}
    for index in np.flatnonzero(active):
        run = group.runs[index]
        batches[index] = sample(run)
        if symmetries is not None:
            frames[index] = run.rng.integers(0, len(symmetries.actions), size=len(batches[index][1]))
    template = next(iter(batches.values()))
    columns = []
    for column, example in enumerate(template):
        blank = np.zeros_like(example)
        columns.append(np.stack([batches[i][column] if i in batches else blank for i in range(group.size)]))
    tensors = tuple(torch.as_tensor(column, device=group.device) for column in columns)
    if symmetries is None:
        return tensors
    blank = np.zeros(len(template[1]), dtype=np.int64)
    which = torch.as_tensor(np.stack([frames.get(i, blank) for i in range(group.size)]), device=group.device)
    if group.mirrors is None:
        group.mirrors = Mirrors(symmetries, group.device)
    return group.mirrors.apply(tensors, which, observation_columns)


def td_targets(learner: Learner, returns: torch.Tensor, next_obs: torch.Tensor, discounts: torch.Tensor,
               double: bool = True) -> torch.Tensor:
    """TD targets of every seed, (S, B), without gradients: Double DQN's return + discount * Q_target(s',
    argmax_a Q_online(s', a)), or with `double` off the original DQN's return + discount * max_a Q_target(s', a)."""
    with torch.no_grad():
        if not double:
            return returns + discounts * learner.target(next_obs).max(dim=2).values
        next_actions = learner.online(next_obs).argmax(dim=2, keepdim=True)
        return returns + discounts * learner.target(next_obs).gather(2, next_actions).squeeze(2)


def td_losses(learner: Learner, batch: tuple[torch.Tensor, ...], double: bool = True) -> torch.Tensor:
    """Each seed's mean Huber loss of Q(s, a) against the TD target (`td_targets`) on (obs, actions, returns,
    next_obs, discounts) columns of shape (S, B, ...): an (S,) tensor."""
    obs, actions, returns, next_obs, discounts = batch[:5]
    target = td_targets(learner, returns, next_obs, discounts, double)
    q = learner.online(obs).gather(2, actions[..., None]).squeeze(2)
    return nn.functional.smooth_l1_loss(q, target, reduction="none").mean(dim=1)


def dqn_update(group: DQNGroup, active: np.ndarray, symmetries: Symmetries | None, *, config: DQNConfig
               ) -> np.ndarray:
    """One DQN gradient step of each active seed on a batch sampled from its replay buffer (Double-DQN targets
    unless `config.double_q` is off); returns the Huber losses."""
    batch = stacked(group, active, lambda run: run.buffer.sample(config.batch_size, run.rng), symmetries)
    losses = td_losses(group.learner, batch, config.double_q)
    group.learner.step(losses, active, config.max_grad_norm)
    return losses.detach().cpu().numpy()


ENTRY = Algorithm(name="rl", label="RL (DQN)", summary="DQN (paper Alg. 1): Double-DQN from interaction",
                  config_type=DQNConfig, train=train, train_group=train_group, policy_type=DQNPolicy,
                  budgets=("episodes", "iterations"), online=True, sweep_axes=("episodes", "iterations"),
                  role=Role.RL)
