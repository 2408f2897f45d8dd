"""Shared test setup: headless pygame, and small worlds."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


from dataclasses import dataclass  # noqa: E402

import pytest  # noqa: E402


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(capsys, monkeypatch):
    """Run `rilnav ARGS` in this process (`rilnav.cli.main.main`), in `cwd`: the exit status and what it printed.
    In-process, a traceback is an exception that fails the test; tests of the real entry point run it as a
    subprocess (tests/test_cli.py)."""
    from rilnav.cli.main import main

    def run(*args: str, cwd=None) -> CliResult:
        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as exit_:
            code = exit_.code
        out = capsys.readouterr()
        return CliResult(code, out.out, out.err)

    return run



def small_world():
    """The 6x6 world with 3 obstacles and 2 movers on which the tests of RIL's arbitrations train parts in
    seconds (their module-level `SMALL`)."""
    from rilnav import GridNavConfig
    from rilnav.worlds import as_world

    return as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))


@pytest.fixture(scope="module")
def small_demos():
    """150 expert demonstrations (dataset seed 0) of `small_world()`."""
    from rilnav.expert.collect import collect_demonstrations

    return collect_demonstrations(small_world(), 150, seed=0)


@pytest.fixture(scope="module")
def good_and_bad(small_demos):
    """A behaviour-cloned policy (good) and an untrained Q-network (bad) in `small_world()`, both with `scores`:
    two parts to arbitrate between."""
    import torch

    from rilnav.agents.base.networks import QNetwork
    from rilnav.agents.base.policies import BCPolicy, DQNPolicy
    from rilnav.agents.bc.bc import BCConfig, train_bc

    world = small_world()
    network, _ = train_bc(small_demos, BCConfig(check_learning=False), seed=0)
    torch.manual_seed(1)
    return BCPolicy(network, world, {}, 0), DQNPolicy(QNetwork(world), world, {}, 0)
