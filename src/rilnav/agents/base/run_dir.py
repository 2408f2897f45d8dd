"""Run directories: `config.json` (world, algorithm, its config, seed, versions), `model.safetensors`
(weights; never pickle) and `metrics.json`, each written atomically; loading validates every part and
names what is wrong."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from rilnav._version import __version__
from rilnav.atomic import atomic_write
from rilnav.worlds import World, WorldError, from_dict

FORMAT_NAME = "rilnav-run"
FORMAT_VERSION = 1
CONFIG_FILE, WEIGHTS_FILE, METRICS_FILE = "config.json", "model.safetensors", "metrics.json"


class CheckpointError(ValueError):
    """A run directory that cannot be loaded; the message names the file and the problem."""


def versions() -> dict[str, str]:
    return {"rilnav": __version__, "torch": torch.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def _write_json(path: Path, value: Any) -> None:
    with atomic_write(path) as file:
        file.write((json.dumps(value, indent=2, allow_nan=False, default=_json_default) + "\n").encode())


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def save_run(run_dir: str | Path, algo: str, world: World, algo_config: dict, seed: int,
             tensors: dict[str, torch.Tensor], metrics: dict | None = None) -> Path:
    """Write a run directory (created if needed; its files are replaced one by one, atomically)."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise CheckpointError(f"cannot write run directory {run_dir}: it is a file")
    if not run_dir.parent.is_dir():
        raise CheckpointError(f"cannot write run directory {run_dir}: folder {run_dir.parent} does not exist")
    run_dir.mkdir(exist_ok=True)
    with atomic_write(run_dir / WEIGHTS_FILE) as file:
        file.write(save_tensors({name: t.detach().cpu().contiguous() for name, t in tensors.items()}))
    _write_json(run_dir / METRICS_FILE, _finite(metrics or {}))
    _write_json(run_dir / CONFIG_FILE, {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "algo": algo, "seed": seed,
        "world": world.to_dict(), "algo_config": algo_config, "versions": versions(),
    })
    return run_dir


def _finite(value: Any) -> Any:
    """NaN and infinities become None (JSON has no NaN)."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(item) for item in value]
    return value


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path} is missing: not a complete rilnav run directory")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path} is not valid JSON (truncated or corrupt?): {error}") from None


def load_run(run_dir: str | Path) -> tuple[dict, World, dict[str, torch.Tensor]]:
    """(config.json contents, the world, the weights) of a run directory; raises `CheckpointError`."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"run directory {run_dir} is a file, not a run directory" if run_dir.exists()
                              else f"run directory {run_dir} does not exist")
    meta = _read_json(run_dir / CONFIG_FILE)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{run_dir / CONFIG_FILE} is not a rilnav run config")
    if meta.get("version") != FORMAT_VERSION:
        written_by = (meta.get("versions") or {}).get("rilnav", "an unknown rilnav")
        raise CheckpointError(f"{run_dir} has run format version {meta.get('version')!r} (written by rilnav "
                              f"{written_by}); this rilnav reads version {FORMAT_VERSION}")
    for key in ("algo", "seed", "world", "algo_config"):
        if key not in meta:
            raise CheckpointError(f"{run_dir / CONFIG_FILE} lacks {key!r}")
    if isinstance(meta["seed"], bool) or not isinstance(meta["seed"], int) or meta["seed"] < 0:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: seed={meta['seed']!r} must be an integer >= 0")
    try:
        world = from_dict(meta["world"])
    except (ValueError, TypeError, WorldError) as error:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: invalid world: {error}") from None
    weights_path = run_dir / WEIGHTS_FILE
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path} is missing: not a complete rilnav run directory")
    try:
        tensors = load_tensors(weights_path.read_bytes())
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{weights_path} is not readable safetensors (truncated or corrupt?): {error}") from None
    return meta, world, tensors


def load_state_dict_checked(module: torch.nn.Module, tensors: dict[str, torch.Tensor], prefix: str,
                            where: Path) -> None:
    """Load `prefix.*` tensors into `module`, naming any missing, unexpected or mis-shaped tensor."""
    wanted = module.state_dict()
    given = {name[len(prefix) + 1:]: t for name, t in tensors.items() if name.startswith(prefix + ".")}
    missing = sorted(set(wanted) - set(given))
    extra = sorted(set(given) - set(wanted))
    if missing or extra:
        raise CheckpointError(f"{where}: weights do not fit the network for this world "
                              f"(missing {missing[:3]}, unexpected {extra[:3]})")
    for name, tensor in given.items():
        if tensor.shape != wanted[name].shape or tensor.dtype != wanted[name].dtype:
            raise CheckpointError(f"{where}: tensor {prefix}.{name} has shape {tuple(tensor.shape)} "
                                  f"{tensor.dtype}, the network needs {tuple(wanted[name].shape)} {wanted[name].dtype}")
        if not torch.isfinite(tensor).all():
            raise CheckpointError(f"{where}: tensor {prefix}.{name} holds NaN or infinite values")
    module.load_state_dict(given)


def read_metrics(run_dir: str | Path) -> dict:
    """The run's training figures; a run directory without them, or with anything but a JSON object, is refused."""
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        raise CheckpointError(f"{path} is missing: not a complete rilnav run directory")
    metrics = _read_json(path)
    if not isinstance(metrics, dict):
        raise CheckpointError(f"{path} must hold a JSON object of training figures, not {type(metrics).__name__}")
    return metrics
