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


def test_a_second_cli_run_loads_every_program_from_the_cache_and_traces_no_solve(tmp_path):
    import h5py
    import numpy as np

    cache = tmp_path / "cache"
    exported = cache / jaxfil._cache.EXPORTED
    # every program written, however short its compilation, so that the second run has them all
    env = _env(JAXFIL_COMPILATION_CACHE=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    _, _, loaded1, programs, where, _ = _cli_run(tmp_path, "first.h5", env)
    # (a program asked for again later in the run is already read back from the cache)
    assert where == str(cache) and 0 <= int(loaded1) < int(programs)
    written = _entries(cache)
    # the solve has no host callbacks (JAX stores no program with one), so everything is stored,
    # and its traced program too (and the classification's velocities)
    assert len(written) == int(programs) - int(loaded1)
    traced = sorted(p.name for p in exported.iterdir())
    assert len(traced) >= 1
    _, _, loaded2, programs2, where, _ = _cli_run(tmp_path, "second.h5", env)
    # every program is answered from the cache, nothing new is stored or exported
    assert int(loaded2) == int(programs2) <= int(programs)
    assert _entries(cache) == written
    assert sorted(p.name for p in exported.iterdir()) == traced
    # opted out: compiled afresh, nothing read or stored
    *_, off_programs = _cli_run(tmp_path, "third.h5", env, "--no-compilation-cache")
    assert int(off_programs) > 0  # (the summary's "persistent compilation cache off" form)
    assert _entries(cache) == written
    assert sorted(p.name for p in exported.iterdir()) == traced
    # the same trajectory, to the bit, from the stored programs and from a fresh compile
    runs = []
    for name in ("first.h5", "second.h5", "third.h5"):
        with h5py.File(tmp_path / name, "r") as f:
            runs.append(f["positions"][...])
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_stored_programs_are_loaded_by_a_later_process_not_traced_again(tmp_path, monkeypatch):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxfil import _cache

    monkeypatch.setattr(_cache, "compilation_cache_dir", lambda: tmp_path)
    monkeypatch.setattr(_cache, "_IN_PROCESS", {})
    calls = []

    def f(x, scale, power):
        calls.append(power)
        return {"y": jnp.sin(x) * scale**power, "n": jnp.sum(x > 0)}

    x, scale = jnp.linspace(-1.0, 2.0, 7), jnp.asarray(3.0)
    want = f(x, scale, 2)
    calls.clear()
    got = _cache.call_stored("f", f, x, scale, 2)
    assert calls == [2]  # traced once, for the export
    stored = sorted(p.name for p in (tmp_path / _cache.EXPORTED).iterdir())
    assert len(stored) == 1 and stored[0].endswith(".jaxexport")
    np.testing.assert_array_equal(got["y"], want["y"])
    assert int(got["n"]) == int(want["n"])
    # uncommitted, as `jax.jit(f)`'s outputs for uncommitted arguments (a caller's jitted
    # function fed them beside other uncommitted values is not compiled a second time)
    assert not got["y"].committed and not want["y"].committed
    # a new static value is a new program; a committed (device) argument is the same program
    _cache.call_stored("f", f, x, scale, 3)
    assert calls == [2, 3] and len(list((tmp_path / _cache.EXPORTED).iterdir())) == 2
    _cache.call_stored("f", f, jax.device_put(x, jax.devices()[0]), scale, 3)
    assert calls == [2, 3]
    # "a later process": nothing in memory, the program read from disk, `f` never traced
    monkeypatch.setattr(_cache, "_IN_PROCESS", {})
    again = _cache.call_stored("f", f, x + 0.5, scale, 2)
    assert calls == [2, 3]
    np.testing.assert_array_equal(again["y"], f(x + 0.5, scale, 2)["y"])
    # a damaged file is exported afresh
    (tmp_path / _cache.EXPORTED / stored[0]).write_bytes(b"not a program")
    monkeypatch.setattr(_cache, "_IN_PROCESS", {})
    calls.clear()
    np.testing.assert_array_equal(_cache.call_stored("f", f, x, scale, 2)["y"], want["y"])
    assert calls == [2]
    # a static argument without a faithful text (printed with its address), and a program
    # with a host callback: called directly, nothing stored, the same values
    before = sorted((tmp_path / _cache.EXPORTED).iterdir())

    def g(x, thing):
        return jax.pure_callback(np.cos, jax.ShapeDtypeStruct(x.shape, x.dtype), x)

    np.testing.assert_array_equal(_cache.call_stored("g", g, x, object()), np.cos(x))
    np.testing.assert_array_equal(_cache.call_stored("g", g, x, 1), np.cos(x))
    assert sorted((tmp_path / _cache.EXPORTED).iterdir()) == before
