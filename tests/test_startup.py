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


def test_nothing_changes_where_numba_can_write(clean_numba_env, tmp_path):
    assert numba_cache.ensure_cache_dir(tmp_path / "package", str(_unwritable(tmp_path))) is None  # sources
    assert numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(tmp_path / "cache")) is None  # ~/.cache
    assert "NUMBA_CACHE_DIR" not in os.environ


def test_a_set_numba_cache_dir_is_kept(clean_numba_env, monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(_unwritable(tmp_path))) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")


def test_neither_writable_gives_a_private_temporary_folder(clean_numba_env, tmp_path):
    """Without it Numba refuses to import the kernels ("cannot cache function ...: no locator available")."""
    import numba.core.config

    path = numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(_unwritable(tmp_path)))
    assert path is not None and os.environ["NUMBA_CACHE_DIR"] == path == numba.core.config.CACHE_DIR
    assert os.path.dirname(path) == str(clean_numba_env)
    info = os.lstat(path)
    assert stat.S_ISDIR(info.st_mode) and not info.st_mode & 0o077
    os.environ.pop("NUMBA_CACHE_DIR")
    assert numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(_unwritable(tmp_path))) == path  # reused


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX permissions")
def test_a_folder_others_can_write_is_not_used(clean_numba_env, tmp_path):
    planted = clean_numba_env / f"rilnav-numba-cache-{os.getuid()}"
    planted.mkdir()
    planted.chmod(0o777)
    path = numba_cache.ensure_cache_dir(_unwritable(tmp_path), str(_unwritable(tmp_path)))
    assert path is not None and path != str(planted) and not os.lstat(path).st_mode & 0o077


def test_numba_user_cache_dir_is_numbas():
    from numba.misc.appdirs import user_cache_dir

    assert numba_cache.numba_user_cache_dir() == user_cache_dir("numba", appauthor=False)
