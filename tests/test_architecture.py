"""The layers of docs/architecture.md hold (an import-linter contract), and the registry is the one list of
algorithms."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_are_kept(monkeypatch):
    importlinter_cli = pytest.importorskip("importlinter.cli")
    monkeypatch.chdir(ROOT)
    assert importlinter_cli.lint_imports(config_filename=str(ROOT / "pyproject.toml")) == 0


def test_the_cli_lists_the_registry_s_algorithms():
    from rilnav.agents import registry
    from rilnav.cli.train_cmd import ALGORITHMS

    assert ALGORITHMS == registry.names()


def test_every_registered_algorithm_declares_what_applies():
    from rilnav.agents import registry

    for name in registry.names():
        entry = registry.get(name)
        assert entry.name == name and entry.policy_type.algo == name
        assert set(entry.budgets) <= set(registry.BUDGETS) and entry.summary
        assert isinstance(entry.config_type(), entry.config_type) or entry.config_type is None
    with pytest.raises(ValueError, match="algo='nope' is unknown: allowed rl, il, ril, qtable"):
        registry.get("nope")
