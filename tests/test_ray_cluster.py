"""`rilnav suite` on a real two-node Ray cluster on this machine (`ray start --head`, then a second `ray start
--address`), with one task's worker process killed mid-run: the suite still completes, with every row exactly once
and the same rows as the process backend."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rilnav.experiments.store import ResultsStore

pytest.importorskip("ray")
pytestmark = pytest.mark.slow

SUITE = ["--worlds", "default", "crowded", "--algos", "rl", "il", "--seeds", "2", "--test-maps", "20",
         "--episodes", "80", "--num-demos", "40", "--ignore-world-budgets"]
METRICS = ("success_rate", "collision_rate", "average_reward", "time_to_goal_steps", "timeout_rate", "episodes")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ray(env: dict, *args: str) -> None:
    ray = shutil.which("ray", path=str(Path(sys.executable).parent)) or "ray"
    subprocess.run([ray, *args], env=env, check=True, capture_output=True, timeout=120)


def _task_worker(seen: set[int]) -> int | None:
    """The pid of a Ray worker process running a suite task now (its title is `ray::_call`), not killed before."""
    listing = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True).stdout
    for line in listing.splitlines():
        pid, _, command = line.strip().partition(" ")
        if command.startswith("ray::_call") and int(pid) not in seen:
            return int(pid)
    return None


def _rows(db: Path) -> dict[tuple, tuple]:
    store = ResultsStore(db, create=False)
    episodes = store.episodes()
    return {(r["sweep"], r["algo"], r["x"], r["seed"]): (tuple(r[m] for m in METRICS),
                                                         episodes[(r["sweep"], r["algo"], r["x"], r["seed"])])
            for r in store.rows()}


def test_the_suite_survives_a_killed_worker_on_a_two_node_cluster(tmp_path):
    port = _free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "token",
           "RAY_AUTH_TOKEN": secrets.token_hex(16), "OMP_NUM_THREADS": "1"}
    _ray(env, "start", "--head", f"--port={port}", "--num-cpus=1", "--include-dashboard=false",
         "--disable-usage-stats")
    try:
        _ray(env, "start", f"--address=127.0.0.1:{port}", "--num-cpus=1", "--disable-usage-stats")
        db = tmp_path / "ray.db"
        suite = subprocess.Popen([sys.executable, "-m", "rilnav", "suite", *SUITE, "--db", str(db), "--backend",
                                  "ray", "--address", f"127.0.0.1:{port}"], env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
        killed: set[int] = set()
        deadline = time.monotonic() + 300
        while suite.poll() is None and not killed and time.monotonic() < deadline:
            pid = _task_worker(killed)
            if pid is not None:
                time.sleep(1.0)  # well into its training
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.add(pid)
                except ProcessLookupError:
                    pass
            time.sleep(0.2)
        output, _ = suite.communicate(timeout=600)
        assert suite.returncode == 0, output
        assert killed, "no task was seen running, so none was killed"
    finally:
        _ray(env, "stop", "--force")

    local = tmp_path / "local.db"
    subprocess.run([sys.executable, "-m", "rilnav", "suite", *SUITE, "--db", str(local)], check=True,
                   capture_output=True, timeout=600)
    on_ray, in_processes = _rows(db), _rows(local)
    assert len(on_ray) == 2 * (2 + 2) + 2 * (1 + 2)  # learners: 2 worlds x 2 algos x 2 seeds; references
    assert on_ray == in_processes
