"""The IL module: behaviour cloning from `Demonstrations` (paper Alg. 2).

Default loss: the paper's Eq. 3, the squared error between the expert's action and the network's output,
read for n discrete actions as the mean squared error between the one-hot expert action and the
softmax of the policy logits, minimised by mini-batch SGD (Eq. 5; with momentum). Option: cross-entropy
with Adam. The demonstrations are split by episode into training and validation; training stops when the
validation accuracy (agreement with the expert) has not improved for `patience` epochs, and the best
epoch's weights are kept. Patience counts only once the fit beats the majority action (`min_gain`); a fit
that never does raises `FitFailed` (docs/reliability.md).

When fine-tuning a trained network (DAgger, RIL's DAgger rounds: `keep_start`), its starting weights compete
too, so it never ends below its start on validation. And a fit that had learned and then predicts one action
on 99% of the validation states (the softmax saturated on it, where the squared error's gradient vanishes and
SGD cannot climb out: seen with MiniGrid's unscaled observations) goes back to its best weights with half the
learning rate, at most `MAX_COLLAPSES` times.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.entry import Algorithm, LearnerConfig, Role, TrainRequest
from rilnav.agents.base.needs import (ACCURACY_ROWS, TRAINED_COPIES, TRANSITION_BYTES, networks_need,
                                      observation_fields, row_bytes)
from rilnav.agents.base.networks import POLICY_HIDDEN, PolicyNetwork, check_hidden
from rilnav.agents.base.policies import BCPolicy
from rilnav.agents.base.quality import FitFailed, check_beats_random
from rilnav.checks import require_bools, require_ints, require_numbers
from rilnav.demos import Demonstrations
from rilnav.memory import Need
from rilnav.worlds import World

LOSSES = ("mse", "cross_entropy")


@dataclass(frozen=True)
class BCConfig(LearnerConfig):
    """Behaviour-cloning hyper-parameters; invalid values raise `ValueError` naming the field."""

    section = "bc"  # (not a field: the kind of part `--set bc.FIELD` and `[algorithm.bc]` set)

    loss: str = "mse"
    """"mse" (paper Eq. 3, with SGD) or "cross_entropy" (with Adam)."""
    hidden: tuple[int, ...] = POLICY_HIDDEN
    """The policy network's layer widths (docs/algorithms.md, "Network width")."""
    learning_rate: float | None = None
    """Step size; None picks the loss's default (SGD 0.1 with momentum 0.9 for mse, Adam 1e-3). The paper's 0.5
    left the grid CNN at chance on seed 3; 0.1 learned on all 10 seeds measured (docs/algorithms.md)."""
    batch_size: int = 256
    """Transitions per mini-batch."""
    max_epochs: int = 60
    """Upper bound on passes over the training split."""
    patience: int = 8
    """Epochs without a better validation accuracy before stopping."""
    validation_fraction: float = 0.1
    """Share of episodes held out for validation."""
    augment: bool = False
    """Train each sample in a random mirrored frame of the map (`symmetry`)."""
    min_gain: float = 0.1
    """A fit has learned once its validation accuracy closes this share of the gap from the majority action's
    share to 1 (0: at once); patience counts only after that."""
    check_learning: bool = True
    """A fit that never learned (`min_gain`) raises `FitFailed` instead of returning a policy at chance; so does
    a trained policy no better than random actions on validation maps (`quality.check_beats_random`)."""

    def __post_init__(self) -> None:
        check_hidden(self)
        if self.loss not in LOSSES:
            raise ValueError(f"loss={self.loss!r} is unknown: allowed {' or '.join(map(repr, LOSSES))}")
        if self.learning_rate is not None and not (isinstance(self.learning_rate, (int, float))
                                                   and 0 < self.learning_rate <= 10):
            raise ValueError(f"learning_rate={self.learning_rate!r} must be a number in (0, 10] or None")
        require_ints(self, ("batch_size", "max_epochs", "patience"))
        require_numbers(self, ("min_gain",), 0, 1)
        require_bools(self, ("augment", "check_learning"))
        if not 0 < self.validation_fraction < 1:
            raise ValueError(f"validation_fraction={self.validation_fraction!r} must be between 0 and 1")

    @property
    def resolved_learning_rate(self) -> float:
        if self.learning_rate is not None:
            return float(self.learning_rate)
        return 0.1 if self.loss == "mse" else 1e-3

    @classmethod
    def matched(cls, ril: Any) -> BCConfig:
        return ril.bc

    def needs(self, world: World, transitions: int) -> list[Need]:
        return bc_needs(world, self, transitions)


@dataclass
class BCLog:
    """Per-epoch history of a behaviour-cloning run."""

    train_loss: list[float] = field(default_factory=list)
    validation_accuracy: list[float] = field(default_factory=list)
    best_epoch: int = -1
    """The epoch whose weights were kept; -1: the starting weights."""
    samples_seen: int = 0
    seconds: float = 0.0
    collapses: int = 0
    """Times the fit, having learned, predicted one action almost everywhere and restarted from its best weights."""


MAX_COLLAPSES = 3
"""Restarts after a collapse (each at half the learning rate) before a fit stops with its best weights."""


def _loss(logits: torch.Tensor, actions: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "cross_entropy":
        return nn.functional.cross_entropy(logits, actions)
    one_hot = nn.functional.one_hot(actions, logits.shape[1]).float()
    return ((torch.softmax(logits, dim=1) - one_hot) ** 2).sum(dim=1).mean()


def accuracy(network: nn.Module, observations: np.ndarray, actions: np.ndarray, device: torch.device,
             batch_size: int = 4096) -> float:
    """Share of states where the network's greedy action equals the demonstrator's."""
    return int((predictions(network, observations, device, batch_size) == actions).sum()) / max(len(actions), 1)


def predictions(network: nn.Module, observations: np.ndarray, device: torch.device, batch_size: int = 4096
                ) -> np.ndarray:
    """The network's greedy action for each observation, (N,) int64."""
    parts = [np.zeros(0, dtype=np.int64)]
    with torch.no_grad():
        for start in range(0, len(observations), batch_size):
            obs = torch.tensor(observations[start:start + batch_size], device=device)  # copy: may be read-only
            parts.append(network(obs).argmax(dim=1).cpu().numpy())
    return np.concatenate(parts)


def one_action(predicted: np.ndarray, share: float = 0.99) -> bool:
    """Whether at least `share` of the predictions are one action (what a collapsed fit outputs everywhere)."""
    return len(predicted) > 0 and np.bincount(predicted).max() >= share * len(predicted)


def bc_needs(world: World, config: BCConfig, transitions: int) -> list[Need]:
    """Behaviour cloning: network, the split and tensor copies of the demonstrations, batches."""
    obs, hidden = world.observation_bytes, config.hidden
    batches = config.batch_size * (2 * obs + row_bytes(world, True, hidden)) + ACCURACY_ROWS * row_bytes(world,
                                                                                                        hidden=hidden)
    return [networks_need(world, TRAINED_COPIES, hidden=hidden),
            Need("copies of the demonstrations", 2 * transitions * (obs + TRANSITION_BYTES),
                 f"the demonstrations' size; {observation_fields(world)}"),
            Need("training batches", batches, f"batch_size; {observation_fields(world)}")]


def train(request: TrainRequest) -> BCPolicy:
    """The registry's train function: a `BCPolicy` cloned from the demonstrations. Its update budget is the
    request's `iterations` (`max_updates`), not a config field, so `with_budgets` leaves the config as it is."""
    demos, config = request.demos, request.algo_config
    network, log = train_bc(demos, config, seed=request.seed, device=request.device, max_updates=request.iterations)
    metrics = {"demonstrations": demos.n_episodes, "transitions": demos.n_transitions,
               "epochs": len(log.train_loss), "best_epoch": log.best_epoch,
               "validation_accuracy": max(log.validation_accuracy, default=float("nan")),
               "train_accuracy": accuracy(network, demos.observations, demos.actions, request.device),
               "samples_per_second": log.samples_seen / max(log.seconds, 1e-9), "seconds": log.seconds}
    policy = BCPolicy(network, request.world, config.to_dict(), request.seed, metrics, device=request.device)
    if config.check_learning:  # agreeing with the expert on most states can still collide on the rest
        check_beats_random(policy, request.world, request.seed,
                           f"behaviour cloning ({demos.n_episodes} demonstrations, validation accuracy "
                           f"{metrics['validation_accuracy']:.3f})",
                           "give more demonstrations or updates, or another learning_rate")
    return policy


def train_bc(demos: Demonstrations, config: BCConfig, seed: int = 0, device: str | torch.device = "cpu",
             max_updates: int | None = None) -> tuple[PolicyNetwork, BCLog]:
    """Clone the demonstrator; returns the best-on-validation policy network and the log.

    `max_updates` caps the gradient updates (the `iterations` budget); validation then runs at the cap.
    """
    torch.manual_seed(seed)
    train, validation = demos.split(config.validation_fraction, seed=seed)
    network = PolicyNetwork(demos.world, config.hidden).to(torch.device(device))
    log = fit_bc(network, (train.observations, train.actions), (validation.observations, validation.actions),
                 config, seed=seed, device=device, max_updates=max_updates, world=demos.world)
    return network, log


def fit_bc(network: nn.Module, train: tuple[np.ndarray, np.ndarray], validation: tuple[np.ndarray, np.ndarray],
           config: BCConfig, seed: int = 0, device: str | torch.device = "cpu",
           max_updates: int | None = None, world: World | None = None,
           keep_start: bool = False) -> BCLog:
    """Train `network` in place on (observations, actions) pairs, early-stopping on the validation pairs.

    Used by `train_bc` and by RIL's DAgger fine-tuning (expert-labelled states the integrated policy visited).
    `world` is needed only with `config.augment` (it sets the mirror symmetries). `keep_start`: the network is
    trained already, and its starting weights compete with every epoch's (a random initialisation must not: on
    a small validation split its accuracy can pass for learned).
    """
    if config.augment and world is None:
        raise ValueError("BC with augment=True needs the world (for its mirror symmetries)")
    device = torch.device(device)
    rng = np.random.default_rng(seed)
    learning_rate = config.resolved_learning_rate
    optimizer = _optimizer(network, config.loss, learning_rate)
    obs_all = torch.tensor(train[0], device=device)  # a copy: the dataset is read-only
    actions_all = torch.tensor(train[1], device=device)
    symmetries = world.symmetries() if config.augment else None
    if config.augment and symmetries is None:
        raise ValueError(f"BC with augment=True needs a world with symmetries; {world.describe()} has none")
    val_obs, val_actions = validation
    majority = majority_share(val_actions)
    log, stale, updates, best_accuracy, best_state = BCLog(), 0, 0, -1.0, None
    if keep_start:
        best_accuracy = accuracy(network, val_obs, val_actions, device)
        best_state = copy.deepcopy(network.state_dict())
    start = time.perf_counter()
    for epoch in range(config.max_epochs):
        order = torch.as_tensor(rng.permutation(len(actions_all)), device=device)
        total = 0.0
        for first in range(0, len(order), config.batch_size):
            rows = order[first:first + config.batch_size]
            obs, actions = obs_all[rows], actions_all[rows]
            if symmetries is not None:
                which = rng.integers(0, len(symmetries.actions), size=len(rows))
                mirrored = symmetries.apply(obs.cpu().numpy(), actions.cpu().numpy(), which)
                obs, actions = (torch.as_tensor(x, device=device) for x in mirrored)
            loss = _loss(network(obs), actions, config.loss)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.item()) * len(rows)
            log.samples_seen += len(rows)
            updates += 1
            if max_updates is not None and updates >= max_updates:
                break
        log.train_loss.append(total / max(min(len(order), first + config.batch_size), 1))
        predicted = predictions(network, val_obs, device)
        val_accuracy = float((predicted == val_actions).sum() / max(len(val_actions), 1))
        log.validation_accuracy.append(val_accuracy)
        if val_accuracy > best_accuracy:
            best_accuracy, stale, log.best_epoch = val_accuracy, 0, epoch
            best_state = copy.deepcopy(network.state_dict())
        elif learned(best_accuracy, majority, config.min_gain):  # no patience on a plateau at chance
            if one_action(predicted):  # collapsed: the softmax saturated on one action
                if log.collapses == MAX_COLLAPSES:
                    break
                log.collapses += 1
                network.load_state_dict(best_state)
                learning_rate /= 2
                optimizer = _optimizer(network, config.loss, learning_rate)
            stale += 1
            if stale >= config.patience:
                break
        if max_updates is not None and updates >= max_updates:
            break
    if best_state is not None:
        network.load_state_dict(best_state)
    log.seconds = time.perf_counter() - start
    if config.check_learning and not learned(best_accuracy, majority, config.min_gain):
        raise FitFailed(f"behaviour cloning did not learn: best validation accuracy {best_accuracy:.3f} after "
                        f"{len(log.validation_accuracy)} epochs ({updates} updates), against {majority:.3f} for always "
                        f"taking the most common action (min_gain={config.min_gain} of the gap to 1 is needed); "
                        "give more demonstrations or updates, or another learning_rate")
    return log


def _optimizer(network: nn.Module, loss: str, learning_rate: float) -> torch.optim.Optimizer:
    """The paper's SGD with momentum for the squared error; Adam for cross-entropy."""
    if loss == "mse":
        return torch.optim.SGD(network.parameters(), lr=learning_rate, momentum=0.9)
    return torch.optim.Adam(network.parameters(), lr=learning_rate)


def majority_share(actions: np.ndarray) -> float:
    """The accuracy of always taking the most common action: what a fit that learned nothing reaches."""
    if len(actions) == 0:
        return 0.0
    return float(np.bincount(np.asarray(actions, dtype=np.int64)).max() / len(actions))


def learned(accuracy: float, majority: float, min_gain: float) -> bool:
    """Whether `accuracy` closes `min_gain` of the gap from the majority share to 1 (always, if it is 1)."""
    return min_gain == 0 or majority >= 1.0 or (accuracy - majority) >= min_gain * (1.0 - majority)


ENTRY = Algorithm(name="il", label="IL (BC)", summary="behaviour cloning (paper Alg. 2) from demonstrations",
                  config_type=BCConfig, train=train, policy_type=BCPolicy, budgets=("iterations",),
                  demonstrations=True, sweep_axes=("episodes", "demos"), role=Role.IL)
