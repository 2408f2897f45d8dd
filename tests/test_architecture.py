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


def test_the_cli_trains_whatever_the_registry_holds(tmp_path, monkeypatch, capsys):
    from rilnav.agents import registry
    from rilnav.agents.il import BCConfig, with_budget
    from rilnav.agents.policies import BCPolicy
    from rilnav.cli.main import main

    class PlainBCPolicy(BCPolicy):
        algo = "plainbc"

    def train_plainbc(request):
        from rilnav.agents.il import train_bc

        network, _ = train_bc(request.demos, request.algo_config, seed=request.seed, max_updates=request.iterations)
        return PlainBCPolicy(network, request.world, request.algo_config.to_dict(), request.seed)

    entry = registry.Algorithm("plainbc", "plain BC", "a registered test algorithm", BCConfig, train_plainbc,
                               PlainBCPolicy, ("iterations",), with_budget, demonstrations=True)
    monkeypatch.setitem(registry.ALGORITHMS, "plainbc", entry)
    monkeypatch.chdir(tmp_path)
    assert main(["train", "plainbc", "--num-demos", "20", "--iterations", "5", "--no-learning-check", "--out",
                 "run"]) == 0
    assert main(["eval", "run", "--test-maps", "5"]) == 0
    assert main(["train", "plainbc", "--episodes", "5", "--out", "other"]) == 2
    assert "--episodes does not apply to plainbc (it takes --iterations)" in capsys.readouterr().err


def test_every_registered_algorithm_declares_what_applies():
    from rilnav.agents import registry

    for name in registry.names():
        entry = registry.get(name)
        assert entry.name == name and entry.policy_type.algo == name
        assert set(entry.budgets) <= set(registry.BUDGETS) and entry.summary
        assert isinstance(entry.config_type(), entry.config_type) or entry.config_type is None
    with pytest.raises(ValueError, match="algo='nope' is unknown: allowed rl, il, ril, qtable"):  # noqa: PT011
        registry.get("nope")
