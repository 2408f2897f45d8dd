"""Startup: what a new user waits for before rilnav does anything (docs/BENCHMARKS.md, "Startup").

Every case runs in a fresh subprocess of this interpreter, with the package's sources copied to an empty temporary
folder put first on PYTHONPATH (no bytecode of rilnav's own, as right after an install; the dependencies keep
the bytecode their install wrote) and NUMBA_CACHE_DIR pointed at an empty temporary folder (no compiled kernels):

- `rilnav --help`: cold (the first run on that copy), warm (again), and with no bytecode at all
  (PYTHONPYCACHEPREFIX at an empty folder: NumPy, Gymnasium, the standard library, all compiled from source, as
  after an install that writes no bytecode, e.g. `uv pip install` without `--compile-bytecode`);
- Numba's first compile: `rilnav.experiments.compare.warm_up` on the learning world (what `compare` compiles
  before its seeds) with an empty cache, and with that cache warm; the difference is the compile;
- `rilnav compare --quick`: first (both caches empty: it includes the compile) and warm (the same caches again);
- workers: a tiny `rilnav compare` of 2 seeds on 2 worker processes with an empty cache, NUMBA_DEBUG_CACHE=1
  counting the processes that compiled each kernel signature (1: only one process compiled it).

Cases are interleaved, repeated, and their medians printed (min-max in brackets). Environment variables that would
change the measurement (PYTHONDONTWRITEBYTECODE, PYTHONPYCACHEPREFIX, NUMBA_CACHE_DIR) are removed from the
children's environment. About 4 minutes on a 2-core machine with the defaults:

    .venv/bin/python benchmarks/startup.py [--repeats 5] [--compile-repeats 3] [--compare-repeats 2]
                                           [--skip help,compile,compare,workers] [--json OUT]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from contextlib import contextmanager
from datetime import date
from pathlib import Path

CASES = ("help", "compile", "compare", "workers")
UNSET = ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX", "NUMBA_CACHE_DIR", "NUMBA_DEBUG_CACHE")

COMPILE_SCRIPT = """
import time
from rilnav.cli.world import LEARNING_OBS_MODE
from rilnav.env.config import GridNavConfig
from rilnav.experiments.compare import warm_up
from rilnav.worlds import as_world

world = as_world(GridNavConfig(obs_mode=LEARNING_OBS_MODE))
start = time.perf_counter()
warm_up(world)
print(time.perf_counter() - start)
"""

TINY_COMPARE = ["--seeds", "2", "--episodes", "5", "--num-demos", "5", "--test-maps", "5", "--small-validation",
                "--workers", "2"]


def rilnav_command() -> list[str]:
    """The `rilnav` console script next to this interpreter (as a user types it), else `python -m rilnav`."""
    script = shutil.which("rilnav", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-m", "rilnav"]


def package_dir() -> Path:
    spec = importlib.util.find_spec("rilnav")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("rilnav is not installed in this interpreter")
    return Path(next(iter(spec.submodule_search_locations)))


class Install:
    """A fresh copy of rilnav's sources and an empty Numba cache, both in a temporary folder: what a process
    sees right after an install. `env()`: the environment of a process that uses them."""

    def __init__(self, source: Path, root: Path) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="install-", dir=root))
        shutil.copytree(source, self.root / "src" / "rilnav", ignore=shutil.ignore_patterns("__pycache__"))
        (self.root / "numba").mkdir()

    def env(self, **extra: str) -> dict[str, str]:
        env = {name: value for name, value in os.environ.items() if name not in UNSET}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(self.root / "src"), os.environ.get("PYTHONPATH")]))
        env["NUMBA_CACHE_DIR"] = str(self.root / "numba")
        env.update(extra)
        return env


def run(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float, str]:
    """(wall seconds, CPU seconds of the process and its children, stdout) of one run; stops on failure."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def summary(values: list[float]) -> dict[str, float | list[float]]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "runs": values}


def measure(args: argparse.Namespace, root: Path) -> dict[str, dict]:
    source, rilnav = package_dir(), rilnav_command()
    samples: dict[str, list[float]] = {}

    def add(name: str, value: float) -> None:
        samples.setdefault(name, []).append(value)

    if "help" not in args.skip:
        for _ in range(args.repeats):
            install = Install(source, root)
            add("help_cold_s", run([*rilnav, "--help"], install.env(), root)[0])
            for _ in range(2):
                add("help_warm_s", run([*rilnav, "--help"], install.env(), root)[0])
            empty = tempfile.mkdtemp(prefix="pycache-", dir=root)
            add("help_no_bytecode_s", run([*rilnav, "--help"], install.env(PYTHONPYCACHEPREFIX=empty), root)[0])
    if "compile" not in args.skip:
        for _ in range(args.compile_repeats):
            install = Install(source, root)
            for name in ("warm_up_cold_s", "warm_up_warm_s"):
                add(name, float(run([sys.executable, "-c", COMPILE_SCRIPT], install.env(), root)[2].split()[-1]))
            add("numba_compile_s", samples["warm_up_cold_s"][-1] - samples["warm_up_warm_s"][-1])
    if "compare" not in args.skip:
        for repeat in range(args.compare_repeats):
            install = Install(source, root)
            for name in ("compare_quick_first", "compare_quick_warm"):
                out = root / f"{name}-{repeat}"
                wall, cpu, _ = run([*rilnav, "compare", "--quick", "--out", str(out)], install.env(), root)
                add(f"{name}_s", wall)
                add(f"{name}_cpu_s", cpu)
    results: dict[str, dict] = {name: summary(values) for name, values in samples.items()}
    if "workers" not in args.skip:
        install = Install(source, root)
        wall, cpu, stdout = run([*rilnav, "compare", *TINY_COMPARE, "--out", str(root / "workers")],
                                install.env(NUMBA_DEBUG_CACHE="1"), root)
        # core._step_kernel-312.py311.1.nbc: kernel core._step_kernel, its first signature
        saved = Counter(re.sub(r"-\d+\.py\d+\.(\d+)\.nbc$", r" #\1", Path(path).name)
                        for path in re.findall(r"\[cache\] data saved to '([^']+)'", stdout))
        results["workers"] = {"wall_s": wall, "cpu_s": cpu, "compiles_per_kernel": dict(sorted(saved.items())),
                              "kernels_compiled_more_than_once": sorted(k for k, n in saved.items() if n > 1)}
    return results


@contextmanager
def scratch(keep: bool):
    root = Path(tempfile.mkdtemp(prefix="rilnav-startup-"))
    try:
        yield root
    finally:
        if keep:
            print(f"kept {root}", file=sys.stderr)
        else:
            shutil.rmtree(root, ignore_errors=True)


def print_table(results: dict[str, dict]) -> None:
    rows = [("help_cold_s", "rilnav --help, cold (first run after an install)"),
            ("help_warm_s", "rilnav --help, warm"),
            ("help_no_bytecode_s", "rilnav --help, no bytecode at all"),
            ("numba_compile_s", "Numba first compile (warm_up cold - warm)"),
            ("warm_up_cold_s", "  warm_up with an empty Numba cache"),
            ("warm_up_warm_s", "  warm_up with the cache warm"),
            ("compare_quick_first_s", "rilnav compare --quick, first (empty caches)"),
            ("compare_quick_warm_s", "rilnav compare --quick, warm"),
            ("compare_quick_first_cpu_s", "  CPU seconds, first"),
            ("compare_quick_warm_cpu_s", "  CPU seconds, warm")]
    for key, label in rows:
        if key in results:
            r = results[key]
            print(f"{label:<48} {r['median']:7.2f} s  [{r['min']:.2f}-{r['max']:.2f}, {len(r['runs'])} runs]")
    if "workers" in results:
        w = results["workers"]
        again = ", ".join(w["kernels_compiled_more_than_once"]) or "none"
        print(f"tiny compare, 2 seeds on 2 workers, empty cache: {w['wall_s']:.1f} s wall, {w['cpu_s']:.1f} s CPU; "
              f"compiled by more than one process: {again}")
        print(f"  compiles per kernel: {w['compiles_per_kernel']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="runs of each --help case (default 5)")
    parser.add_argument("--compile-repeats", type=int, default=3, help="cold/warm pairs for the compile (default 3)")
    parser.add_argument("--compare-repeats", type=int, default=2,
                        help="first/warm pairs of `compare --quick` (default 2; about 45 s each)")
    parser.add_argument("--skip", type=lambda text: set(filter(None, text.split(","))), default=set(),
                        help=f"cases to leave out, comma-separated: {','.join(CASES)}")
    parser.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (copies, caches, outputs)")
    args = parser.parse_args()
    if args.skip - set(CASES):
        parser.error(f"--skip: unknown {', '.join(sorted(args.skip - set(CASES)))}; allowed {','.join(CASES)}")
    if min(args.repeats, args.compile_repeats, args.compare_repeats) < 1:
        parser.error("repeats must be >= 1")
    import numba

    header = {"date": date.today().isoformat(), "python": platform.python_version(), "numba": numba.__version__,
              "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
              "rilnav": " ".join(rilnav_command()), "package": str(package_dir())}
    print(f"rilnav startup, {header['date']}: Python {header['python']}, Numba {header['numba']}, "
          f"{header['cores']} cores; medians")
    with scratch(args.keep) as root:
        results = measure(args, root)
    print_table(results)
    if args.json:
        Path(args.json).write_text(json.dumps({**header, **results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
