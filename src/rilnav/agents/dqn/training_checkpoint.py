"""Training checkpoints of a DQN run: one safetensors file (never pickle) holding the networks, the optimiser,
the replay buffer (optional), the envs' state and the pending n-step transitions, with the counters, the random
generator's state and the configuration as JSON in its header, and a SHA-256 of the arrays so a corrupt file
is refused. Written atomically: a reader sees the previous checkpoint or the new one, never half of one.
With the replay buffer saved, a resumed run is bit-identical to the uninterrupted one in a world whose vector
env can snapshot its state (GridNav); in other worlds the envs restart on fresh training maps at the resumed
episode count (the learner's state is restored exactly, the episodes in flight are not)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load as load_arrays
from safetensors.numpy import save as save_arrays

from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.run_dir import CheckpointError, versions
from rilnav.agents.dqn.dqn import ENTRY, DQNConfig, DQNGroup, DQNRun, TrainingLog
from rilnav.agents.dqn.learner import make_learner
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.atomic import atomic_write
from rilnav.worlds import World, from_dict

FORMAT_NAME = "rilnav-dqn-checkpoint"
FORMAT_VERSION = 1
CHECKPOINT_FILE = "checkpoint.safetensors"


def _digest(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        digest.update(name.encode())
        digest.update(str(arrays[name].dtype).encode() + str(arrays[name].shape).encode())
        digest.update(np.ascontiguousarray(arrays[name]).tobytes())
    return digest.hexdigest()


def save_checkpoint(path: str | Path, run: DQNRun, world: World, config: DQNConfig, seed: int,
                    replay: bool = True, job: dict | None = None) -> Path:
    """Write `run`'s state to `path` atomically; `replay=False` leaves the replay buffer out (smaller; the
    resumed run then refills it before learning again, so it no longer equals the uninterrupted one). `job`:
    what else resuming needs (JSON), e.g. that the DQN is RIL's RL part and where its demonstrations are."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    for prefix, module in (("q_net", run.q_net), ("target_net", run.target_net)):
        arrays.update({f"{prefix}.{k}": v.detach().cpu().numpy() for k, v in module.state_dict().items()})
    optimizer = {"state": run.group.learner.optimizer_state(run.index)}
    for index, state in optimizer["state"].items():
        arrays.update({f"optimizer.{index}.{k}": v.detach().cpu().numpy().reshape(-1) for k, v in state.items()})
    envs_saved = callable(getattr(run.envs, "snapshot", None))
    if envs_saved:
        arrays.update({f"env.{k}": v for k, v in run.envs.snapshot().items()})
    arrays["obs"], arrays["resetting"] = np.asarray(run.obs), run.resetting.copy()
    arrays["episode_steps"] = np.asarray(run.episode_steps, dtype=np.int64).copy()
    buffer = run.buffer
    if replay:
        for name in buffer.columns:
            arrays[f"replay.{name}"] = getattr(buffer, name)[:buffer.size].copy()
    pending = _pending(run.n_step)
    arrays.update(pending)
    header = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "world": world.to_dict(), "dqn": config.to_dict(),
        "seed": seed, "log": asdict(run.log), "update_credit": run.update_credit,
        "rng": run.rng.bit_generator.state, "torch_rng": torch.get_rng_state().numpy().tolist(),
        "optimizer_state_keys": sorted(optimizer["state"]),
        "replay": {"saved": replay, "size": buffer.size, "next": buffer._next, "one_step": buffer.one_step},
        "envs_saved": envs_saved, "extra": run.extra,
        "versions": versions(), "sha256": _digest(arrays), "job": job or {"algo": ENTRY.name},
    }
    arrays = {name: np.ascontiguousarray(value) for name, value in arrays.items()}
    data = save_arrays(arrays, metadata={"rilnav": json.dumps(header, allow_nan=True)})
    with atomic_write(path) as file:
        file.write(data)
    return path


def _pending(n_step: NStepReturns) -> dict[str, np.ndarray]:
    """The n-step accumulator's queued (obs, action, reward) triples per env, as flat arrays."""
    queues = n_step._queues
    lengths = np.array([len(q) for q in queues], dtype=np.int64)
    items = [item for q in queues for item in q]
    if not items:
        return {"pending.lengths": lengths}
    return {"pending.lengths": lengths, "pending.obs": np.stack([i[0] for i in items]),
            "pending.actions": np.array([i[1] for i in items], dtype=np.int64),
            "pending.rewards": np.array([i[2] for i in items], dtype=np.float64)}


def read_checkpoint(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(header, arrays) of a checkpoint file, checked; raises `CheckpointError` naming the file and problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path} does not exist: no training checkpoint to resume from")
    try:
        raw = path.read_bytes()
        arrays = load_arrays(raw)
        header_length = int.from_bytes(raw[:8], "little")
        metadata = json.loads(raw[8:8 + header_length]).get("__metadata__") or {}
        header = json.loads(metadata["rilnav"])
    except (SafetensorError, OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as error:
        raise CheckpointError(f"{path} is not a readable training checkpoint (truncated or corrupt?): "
                              f"{error}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{path} is not a rilnav training checkpoint")
    if header.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} has checkpoint format version {header.get('version')!r}; this rilnav reads "
                              f"version {FORMAT_VERSION}")
    if header.get("sha256") != _digest(arrays):
        raise CheckpointError(f"{path} is corrupt: its arrays do not match their stored checksum")
    return header, arrays


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu"
                    ) -> tuple[World, DQNConfig, int, DQNRun]:
    """(world, DQN config, seed, run) restored from a checkpoint; raises `CheckpointError` when it is unusable."""
    header, arrays = read_checkpoint(path)
    try:
        return _restore(header, arrays, torch.device(device))
    except (KeyError, ValueError, TypeError, RuntimeError, IndexError) as error:
        raise CheckpointError(f"{path} does not hold a consistent DQN run: {error}") from None


def _restore(header: dict, arrays: dict[str, np.ndarray], device: torch.device
             ) -> tuple[World, DQNConfig, int, DQNRun]:
    world = from_dict(header["world"])
    config = DQNConfig(**header["dqn"])
    seed = header["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed {seed!r} is not a non-negative integer")
    networks = []
    for prefix in ("q_net", "target_net"):
        network = QNetwork(world, config.hidden).to(device)
        wanted = network.state_dict()
        given = {k: torch.from_numpy(arrays[f"{prefix}.{k}"].copy()) for k in wanted}
        for name, tensor in given.items():
            if tensor.shape != wanted[name].shape or tensor.dtype != wanted[name].dtype:
                raise ValueError(f"{prefix}.{name} has shape {tuple(tensor.shape)}, the network needs "
                                 f"{tuple(wanted[name].shape)}")
        network.load_state_dict(given)
        networks.append(network)
    q_net, target_net = networks
    template = {index: torch.zeros_like(param) for index, param in enumerate(q_net.parameters())}
    state = {}
    for index in header["optimizer_state_keys"]:
        entry = {}
        for key in ("exp_avg", "exp_avg_sq"):
            entry[key] = torch.from_numpy(arrays[f"optimizer.{index}.{key}"].copy()).reshape(template[index].shape)
        entry["step"] = torch.from_numpy(arrays[f"optimizer.{index}.step"].copy()).reshape(())
        state[index] = entry
    if state and sorted(state) != sorted(template):  # (empty: no update yet)
        raise ValueError(f"the optimiser state covers parameters {sorted(state)}, the network has {sorted(template)}")

    replay = header["replay"]
    one_step = replay.get("one_step", False)
    if not isinstance(one_step, bool):
        raise ValueError(f"replay.one_step {one_step!r} is not a boolean")
    buffer = ReplayBuffer(config.buffer_size, world.observation_shape, world.observation_dtype, one_step)
    if replay["saved"]:
        size = int(replay["size"])
        if not 0 <= size <= config.buffer_size or not 0 <= int(replay["next"]) < max(config.buffer_size, 1):
            raise ValueError(f"replay size {size} / position {replay['next']} do not fit buffer_size "
                             f"{config.buffer_size}")
        buffer.reserve(size)
        for name in buffer.columns:
            stored = arrays[f"replay.{name}"]
            target = getattr(buffer, name)
            if stored.shape != (size, *target.shape[1:]) or stored.dtype != target.dtype:
                raise ValueError(f"replay.{name} has shape {stored.shape} {stored.dtype}, expected "
                                 f"{(size, *target.shape[1:])} {target.dtype}")
            target[:size] = stored
        if ((buffer.actions[:size] < 0) | (buffer.actions[:size] >= world.n_actions)).any():
            raise ValueError(f"replay actions must lie in 0..{world.n_actions - 1}")
        buffer.size, buffer._next = size, int(replay["next"])

    n_step = NStepReturns(config.n_step, config.gamma, config.num_envs, one_step)
    lengths = arrays["pending.lengths"]
    if lengths.shape != (config.num_envs,) or lengths.min(initial=0) < 0 or lengths.max(initial=0) >= config.n_step:
        raise ValueError("pending n-step lengths do not fit num_envs and n_step")
    envs_saved = header.get("envs_saved", True)
    offset = 0
    for env, length in enumerate(lengths if envs_saved else ()):  # restarted envs: their episodes are gone
        for row in range(offset, offset + int(length)):
            n_step._queues[env].append((arrays["pending.obs"][row], arrays["pending.actions"][row],
                                        arrays["pending.rewards"][row]))
        offset += int(length)

    envs = world.vector_env(config.num_envs)
    obs, resetting = arrays["obs"], arrays["resetting"]
    if envs_saved:
        env_arrays = {k[len("env."):]: v for k, v in arrays.items() if k.startswith("env.")}
        envs.reset(seed=[int(s) for s in env_arrays["seed"]])
        envs.restore(env_arrays)
    else:  # fresh training maps after those the run has played
        episodes = int(header["log"]["episodes"])
        obs, _ = envs.reset(seed=[int(s) for s in world.seeds.train(config.num_envs + episodes, seed)[episodes:]])
        resetting = np.zeros(config.num_envs, dtype=np.bool_)
    if obs.shape != envs.observation_space.shape or obs.dtype != world.observation_dtype \
            or resetting.shape != (config.num_envs,):
        raise ValueError("the saved observations do not fit the envs")

    rng = np.random.default_rng()
    rng.bit_generator.state = header["rng"]
    torch.set_rng_state(torch.tensor(header["torch_rng"], dtype=torch.uint8))
    log = TrainingLog(**header["log"])
    episode_steps = arrays.get("episode_steps", np.zeros(config.num_envs, dtype=np.int64))
    if episode_steps.shape != (config.num_envs,) or episode_steps.min(initial=0) < 0:
        raise ValueError("episode_steps do not fit num_envs")
    if not envs_saved:  # restarted envs begin new episodes
        episode_steps = np.zeros(config.num_envs, dtype=np.int64)
    extra = header.get("extra", {})
    if not isinstance(extra, dict):
        raise ValueError(f"extra {extra!r} is not an object")
    run = DQNRun(buffer, n_step, rng, envs, obs.copy(), resetting.astype(np.bool_), log, float(header["update_credit"]),
                 episode_steps.astype(np.int64), extra, seed=seed)
    learner = make_learner([q_net], config.learning_rate, device)
    learner.load(0, q_net, target_net, state)
    DQNGroup(world, config, learner, [run], device)  # (sets the run's group)
    return world, config, seed, run


def checkpoint_job(path: str | Path, online: tuple[str, ...]) -> dict[str, Any]:
    """The `job` a checkpoint was saved with (`{"algo": "rl"}` for a plain DQN run), checked like a load: its
    algorithm must be one of `online` (the registry's online learners)."""
    job = read_checkpoint(path)[0].get("job")
    if not isinstance(job, dict) or job.get("algo") not in online:
        raise CheckpointError(f"{path} does not say which training it belongs to (job {job!r})")
    return job


class Checkpointer:
    """`on_step` hook of `train_dqn`: keeps the latest run state and writes a checkpoint every `every` finished
    episodes (None: only when `save` is called, e.g. on Ctrl-C)."""

    def __init__(self, path: str | Path, world: World, config: DQNConfig, seed: int,
                 every: int | None = None, replay: bool = True, start_episodes: int = 0,
                 job: dict | None = None) -> None:
        if every is not None and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
            raise ValueError(f"checkpoint every {every!r} episodes: must be an integer >= 1")
        self.path, self.world, self.config, self.seed = Path(path), world, config, seed
        self.every, self.replay, self.job = every, replay, job
        self.run: DQNRun | None = None
        self.saved = 0
        self._next_at = None if every is None else (start_episodes // every + 1) * every

    def __call__(self, run: DQNRun) -> None:
        self.run = run
        if self._next_at is not None and run.log.episodes >= self._next_at:
            self.save()
            self._next_at = (run.log.episodes // self.every + 1) * self.every

    def save(self) -> Path | None:
        """Write the latest state (None when no step has run yet)."""
        if self.run is None:
            return None
        self.saved += 1
        return save_checkpoint(self.path, self.run, self.world, self.config, self.seed, self.replay, self.job)
