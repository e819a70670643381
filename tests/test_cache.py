"""JAX's persistent compilation cache: on by default in a per-user directory, a directory the
user gave JAX kept, off on request; the command line reports its compile time and a second run
loads from the cache every program the first one stored."""

import os
import re
import subprocess
import sys

import pytest

import jaxfil

_CACHE_KEYS = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_COMPILATION_CACHE_MAX_SIZE",
    "JAXFIL_COMPILATION_CACHE",
)


def _env(**extra):
    """This environment without the test run's own cache settings (tests/conftest.py)."""
    env = {k: v for k, v in os.environ.items() if k not in _CACHE_KEYS}
    return {**env, **extra}


def _cache_dir_in_new_process(env):
    code = "import jaxfil; print(jaxfil.compilation_cache_dir())"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="XDG layout")
def test_import_turns_the_cache_on_in_the_per_user_directory(tmp_path):
    env = _env(XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert _cache_dir_in_new_process(env) == str(tmp_path / "xdg" / "jaxfil" / "xla")
    assert (tmp_path / "xdg" / "jaxfil" / "xla").is_dir()
    env = _env(HOME=str(tmp_path / "home"))
    env.pop("XDG_CACHE_HOME", None)
    assert _cache_dir_in_new_process(env) == str(tmp_path / "home" / ".cache" / "jaxfil" / "xla")


def test_a_directory_given_to_jax_is_kept_and_off_turns_the_cache_off(tmp_path):
    xdg = tmp_path / "xdg"
    mine = tmp_path / "mine"
    assert _cache_dir_in_new_process(
        _env(JAX_COMPILATION_CACHE_DIR=str(mine), XDG_CACHE_HOME=str(xdg))
    ) == str(mine)
    assert not xdg.exists()  # jaxfil made no directory of its own
    chosen = tmp_path / "chosen"
    env = _env(JAXFIL_COMPILATION_CACHE=str(chosen), XDG_CACHE_HOME=str(xdg))
    assert _cache_dir_in_new_process(env) == str(chosen)
    for off in ("off", "0", "OFF"):
        env = _env(JAXFIL_COMPILATION_CACHE=off, XDG_CACHE_HOME=str(xdg))
        assert _cache_dir_in_new_process(env) == "None"
    assert not xdg.exists()


def test_an_unusable_directory_warns_and_changes_nothing(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    before = jaxfil.compilation_cache_dir()
    with pytest.warns(UserWarning, match="no persistent compilation cache.*JAXFIL_COMPILATION"):
        assert jaxfil.enable_compilation_cache(blocker / "xla") is None
    assert jaxfil.compilation_cache_dir() == before


_TINY_RUN = """
[filament]
n_beads = 6
boundary = "tethered"
[activity]
activity_number = 50.0
[run]
t_final = 20.0
n_saves = 3
[output]
picture = false
movie = false
"""

_SUMMARY = re.compile(
    r"compilation ([0-9.]+) s \(tracing [0-9.]+ s, lowering [0-9.]+ s, XLA ([0-9.]+) s; "
    r"(?:(\d+) of (\d+) programs loaded from the cache in (\S+)|(\d+) programs, persistent "
    r"compilation cache off)\)"
)


def _cli_run(tmp_path, name, env, *options):
    cfg = tmp_path / "run.toml"
    cfg.write_text(_TINY_RUN)
    proc = subprocess.run(
        [sys.executable, "-m", "jaxfil", "run", str(cfg), "-o", str(tmp_path / name), *options],
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    found = _SUMMARY.findall(proc.stderr)
    assert len(found) == 1, proc.stderr
    return found[0]


def _entries(path):
    """The programs stored in a cache directory (JAX writes `<key>-cache`, and `<key>-atime`
    for its least-recently-used eviction)."""
    return sorted(p.name for p in path.glob("*-cache")) if path.exists() else []


def test_a_second_cli_run_loads_every_stored_program_from_the_cache(tmp_path):
    cache = tmp_path / "cache"
    # every program written, however short its compilation, so that the second run has them all
    env = _env(JAXFIL_COMPILATION_CACHE=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    _, _, loaded1, programs, where, _ = _cli_run(tmp_path, "first.h5", env)
    # (a program asked for again later in the run is already read back from the cache)
    assert where == str(cache) and 0 <= int(loaded1) < int(programs)
    written = _entries(cache)
    # JAX stores no program with host callbacks: the solve, whose progress bar and diffrax's
    # checks of traced save times are callbacks, is compiled again by every run (issue 20)
    assert 0 < len(written) < int(programs)
    _, _, loaded2, programs2, where, _ = _cli_run(tmp_path, "second.h5", env)
    # every request for a stored program is answered from the cache
    assert programs2 == programs and int(loaded2) == int(loaded1) + len(written)
    assert _entries(cache) == written  # nothing new to store
    # opted out: compiled afresh, nothing read or stored
    *_, off_programs = _cli_run(tmp_path, "third.h5", env, "--no-compilation-cache")
    assert int(off_programs) == int(programs)
    assert _entries(cache) == written
