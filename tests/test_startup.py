"""Startup: the CLI and `import rilnav` stay light, and Numba always has a cache folder it can write
(docs/BENCHMARKS.md, "Startup"; benchmarks/startup.py measures the times)."""

import os
import stat
import subprocess
import sys
import tempfile

import pytest

from rilnav.env import numba_cache


def test_the_cli_imports_neither_torch_nor_numba():
    """`rilnav --help` and every argument error answer without loading torch or Numba (about 0.2 s of 0.4 s
    measured, and most of a 2 s first run with no bytecode); the subcommands import them when they run."""
    code = ("import sys, rilnav, rilnav.cli.main\n"
            "print(sorted(m for m in ('torch', 'numba', 'scipy', 'matplotlib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_the_worlds_still_export_gridnav_world():
    import rilnav.worlds
    from rilnav.worlds import GridNavWorld
    from rilnav.worlds.gridnav import GridNavWorld as direct

    assert GridNavWorld is direct is rilnav.worlds.GridNavWorld
    assert "GridNavWorld" in rilnav.worlds.__all__
    with pytest.raises(AttributeError):
        rilnav.worlds.NoSuchWorld  # noqa: B018


@pytest.fixture
def clean_numba_env(monkeypatch, tmp_path):
    """No NUMBA_CACHE_DIR, Numba's setting restored afterwards, and the temporary directory inside tmp_path."""
    import numba.core.config

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.core.config, "CACHE_DIR", numba.core.config.CACHE_DIR)
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    return temp


def _unwritable(tmp_path):
    """A folder no one can create, root included: its parent is a regular file."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    return blocker / "folder"


def _package(tmp_path, helper_value: int = 1):
    """A package laid out like rilnav's kernel folders: `env/kernel.py` caches a kernel that inlines `env/helper.py`'s
    jitted helper (the case Numba's own cache misses: a change in another file)."""
    package = tmp_path / "pkg"
    (package / "env").mkdir(parents=True, exist_ok=True)
    (package / "expert").mkdir(exist_ok=True)
    (package / "__init__.py").write_text("")
    (package / "env" / "__init__.py").write_text("")
    helper = f"from numba import njit\n\n@njit\ndef value():\n    return {helper_value}\n"
    (package / "env" / "helper.py").write_text(helper)
    (package / "env" / "kernel.py").write_text("from numba import njit\nfrom pkg.env.helper import value\n\n"
                                               "@njit(cache=True)\ndef kernel(x):\n    return x + value()\n")
    return package


def test_the_cache_folder_is_keyed_on_every_kernel_source_and_numba(clean_numba_env, tmp_path, monkeypatch):
    package = _package(tmp_path)
    key = numba_cache.kernel_key(package)
    path = numba_cache.ensure_cache_dir(package, str(tmp_path / "cache"))
    assert path == str(tmp_path / "cache" / f"rilnav-{key}") and os.environ["NUMBA_CACHE_DIR"] == path
    (package / "env" / "helper.py").write_text((package / "env" / "helper.py").read_text() + "# changed\n")
    assert numba_cache.kernel_key(package) != key  # a helper's change is a new folder
    monkeypatch.setattr(numba_cache.metadata, "version", lambda name: "0.0-other")
    assert numba_cache.kernel_key(_package(tmp_path)) != key  # so is another Numba
    assert numba_cache.kernel_key() != numba_cache.kernel_key(package)  # and rilnav's own sources are hashed


def _run_kernel(tmp_path, cache: str) -> str:
    """Import the package's kernel in a fresh process, with rilnav's keyed cache folder (`keyed`) or Numba's own
    cache next to the sources (`numba`), and print kernel(1)."""
    # rilnav's module alone: importing rilnav would key the folder on its own sources
    setup = ("import importlib.util; "
             f"spec = importlib.util.spec_from_file_location('numba_cache', {numba_cache.__file__!r}); "
             "module = importlib.util.module_from_spec(spec); spec.loader.exec_module(module); "
             f"module.ensure_cache_dir({str(tmp_path / 'pkg')!r}, {str(tmp_path / 'cache')!r}); "
             if cache == "keyed" else "")
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(tmp_path)
    done = subprocess.run([sys.executable, "-c", setup + "from pkg.env.kernel import kernel; print(kernel(1))"],
                          capture_output=True, text=True, check=True, env=env)
    return done.stdout.strip()


@pytest.mark.parametrize("cache, after_the_change", [("numba", "2"), ("keyed", "11")])
def test_a_changed_helper_is_seen_only_with_the_keyed_cache(tmp_path, cache, after_the_change):
    """Numba's own cache keeps running the old kernel after a helper in another file changed (kernel(1) still 2);
    rilnav's keyed folder compiles it anew (11)."""
    _package(tmp_path, helper_value=1)
    assert _run_kernel(tmp_path, cache) == "2"  # compiled and cached
    assert _run_kernel(tmp_path, cache) == "2"  # loaded from the cache
    _package(tmp_path, helper_value=10)
    assert _run_kernel(tmp_path, cache) == after_the_change


def test_a_set_numba_cache_dir_is_kept(clean_numba_env, monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(_unwritable(tmp_path))) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")


def test_an_unwritable_user_cache_gives_a_private_temporary_folder(clean_numba_env, tmp_path):
    """Without it Numba refuses to import the kernels ("cannot cache function ...: no locator available")."""
    import numba.core.config

    package = _package(tmp_path)
    path = numba_cache.ensure_cache_dir(package, str(_unwritable(tmp_path)))
    assert path is not None and os.environ["NUMBA_CACHE_DIR"] == path == numba.core.config.CACHE_DIR
    assert os.path.basename(path) == f"rilnav-{numba_cache.kernel_key(package)}"
    assert os.path.dirname(os.path.dirname(path)) == str(clean_numba_env)
    private = os.lstat(os.path.dirname(path))
    assert stat.S_ISDIR(private.st_mode) and not private.st_mode & 0o077
    os.environ.pop("NUMBA_CACHE_DIR")
    assert numba_cache.ensure_cache_dir(package, str(_unwritable(tmp_path))) == path  # reused


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX permissions")
def test_a_folder_others_can_write_is_not_used(clean_numba_env, tmp_path):
    planted = clean_numba_env / f"rilnav-numba-cache-{os.getuid()}"
    planted.mkdir()
    planted.chmod(0o777)
    path = numba_cache.ensure_cache_dir(_package(tmp_path), str(_unwritable(tmp_path)))
    assert path is not None and os.path.dirname(path) != str(planted)
    assert not os.lstat(os.path.dirname(path)).st_mode & 0o077


def test_numba_user_cache_dir_is_numbas():
    from numba.misc.appdirs import user_cache_dir

    assert numba_cache.numba_user_cache_dir() == user_cache_dir("numba", appauthor=False)
