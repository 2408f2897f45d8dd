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
