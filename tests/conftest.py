import contextlib
import os
import shutil
import tempfile

import numpy as np
import pytest

# Compilation, not computation, bounds this suite (about 70 % of its time is XLA:CPU compiling a
# few thousand distinct programs, most of them run for milliseconds). Two settings of the XLA
# compiler make that cheaper without changing what any program computes (IEEE arithmetic either
# way; results differ from the default build by round-off only):
# - `--xla_cpu_use_fusion_emitters=false`: XLA:CPU's older elemental emitter for fused loops,
#   0.54-0.81x the compile time of three typical programs at 0.64-1.05x their run time
#   (`experiments/bench_test_compile.py`, 2026-12-17);
# - `jax_disable_most_optimizations` (LLVM at -O0) for every test not marked `optimized`:
#   another 0.54-0.70x off the compile time, at 1.9-4.6x the run time of the compiled code,
#   so the tests whose compiled programs run for long keep the full optimisation. Together:
#   the suite's XLA time 2009 s -> 283 s, its wall time 1417 s -> 347 s (in-tree, 2 cores).
# `JAXFIL_TEST_XLA=default` runs the suite with XLA's own defaults (what users get). Set before
# JAX is imported: XLA reads its flags once, when the backend starts.
_XLA_ENV = "JAXFIL_TEST_XLA"
_FAST_COMPILE = os.environ.get(_XLA_ENV, "fast-compile").lower() != "default"
if _FAST_COMPILE and "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false"
    ).strip()
# The `jaxfil` processes that tests start (the CLI's runs, resumes and cache checks) compile
# the same way, -O0 included (JAX reads the variable at import): a tiny `jaxfil run` 16.7 s ->
# 13.9 s. A test marked `optimized` changes only its own process.
if _FAST_COMPILE:
    os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

# Each pytest-xdist worker its own share of the cores (one each on a 2-core machine). XLA:CPU
# sizes its thread pool by the cores a process may run on, and two workers each running every
# program on all the cores contend for them. Measured on 2 cores with a period solve of the
# tethered N = 32 beat: 20.7 s alone on both cores, 20.9 s alone on one, 20.5 s and 20.9 s for
# two processes at once each pinned to its own core (two unpinned processes thrash: several
# times slower each). `JAXFIL_TEST_PIN=off` leaves the affinity alone.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if (
    _WORKER.startswith("gw")
    and hasattr(os, "sched_setaffinity")
    and os.environ.get("JAXFIL_TEST_PIN", "").lower() != "off"
):
    _CPUS = sorted(os.sched_getaffinity(0))
    _N_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
    if 1 < _N_WORKERS <= len(_CPUS):
        _SHARE = len(_CPUS) // _N_WORKERS
        _INDEX = int(_WORKER[2:]) % _N_WORKERS
        os.sched_setaffinity(0, set(_CPUS[_INDEX * _SHARE : (_INDEX + 1) * _SHARE]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# JAX's persistent compilation cache, shared by the pytest-xdist workers of this run only.
# The suite is bound by XLA compilation, and tests in different files and workers compile the
# same programs (the same solves at the same shapes): with the cache each is compiled once per
# run. The controlling process (the first to import this file) makes a fresh directory, the
# workers it starts inherit its path, and it is removed when the run ends, so a run never
# reuses what an earlier run compiled. `JAXFIL_TEST_COMPILATION_CACHE=off` compiles everything
# in every process. Set before jaxfil is imported: JAX decides at its first compilation whether
# the cache is used.
_CACHE_ENV = "JAXFIL_TEST_COMPILATION_CACHE"
_CACHE_OWNED = None
if os.environ.get(_CACHE_ENV, "").lower() == "off":
    os.environ["JAXFIL_COMPILATION_CACHE"] = "off"  # nor jaxfil's per-user cache
else:
    if _CACHE_ENV not in os.environ:
        _CACHE_OWNED = tempfile.mkdtemp(prefix="jaxfil-test-xla-cache-")
        os.environ[_CACHE_ENV] = _CACHE_OWNED
    jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
    # every program, small ones too: the `jaxfil` processes that tests start (and other
    # workers) then load the few dozen small eager operations of a run instead of compiling them
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # the same cache for the `jaxfil` processes that tests start (JAX reads these at import)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_CACHE_ENV]
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

import jaxfil  # noqa: E402,F401  (imports after the config so x64 holds everywhere)

# `JAXFIL_TEST_PROFILE=DIR`: every process of the run appends one JSON line per test to
# DIR/<pid>.jsonl with the wall time of the test (setup, call and teardown together) and the
# seconds JAX spent in it tracing, lowering to MLIR and compiling with XLA (or loading from the
# persistent cache), with the number of XLA compilations and cache hits and the slowest programs.
# Summarise with `python tests/profile_summary.py DIR`. Off by default; it costs nothing then.
_PROFILE_DIR = os.environ.get("JAXFIL_TEST_PROFILE")
_PROFILE = None
if _PROFILE_DIR:
    import collections
    import json
    import time

    from jax import monitoring

    _PROFILE = collections.defaultdict(float)
    _PROGRAMS = collections.defaultdict(float)
    _EVENTS = {
        "/jax/core/compile/jaxpr_trace_duration": "trace_s",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
        "/jax/core/compile/backend_compile_duration": "xla_s",
    }

    def _on_duration(event, duration, fun_name=None, **kwargs):
        key = _EVENTS.get(event)
        if key is not None:
            _PROFILE[key] += duration
            if key == "xla_s":
                _PROFILE["n_xla"] += 1
                _PROGRAMS[str(fun_name)] += duration

    def _on_event(event, **kwargs):
        if event == "/jax/compilation_cache/cache_hits":
            _PROFILE["cache_hits"] += 1

    monitoring.register_event_duration_secs_listener(_on_duration)
    monitoring.register_event_listener(_on_event)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _PROFILE.clear()
        _PROGRAMS.clear()
        t0 = time.perf_counter()
        yield
        record = {"test": item.nodeid, "wall_s": time.perf_counter() - t0, **_PROFILE}
        record["programs"] = sorted(_PROGRAMS.items(), key=lambda kv: -kv[1])[:5]
        os.makedirs(_PROFILE_DIR, exist_ok=True)
        with open(os.path.join(_PROFILE_DIR, f"{os.getpid()}.jsonl"), "a") as fh:
            fh.write(json.dumps(record) + "\n")


jax.config.update("jax_disable_most_optimizations", _FAST_COMPILE)


@contextlib.contextmanager
def optimized_compilation():
    """XLA's full optimisation for what is compiled inside the block: for fixtures whose
    compiled programs run for long (a test marked `optimized` gets it for its whole body)."""
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", previous)


@pytest.fixture(autouse=True)
def _compiler_optimisation(request):
    if request.node.get_closest_marker("optimized") is None:
        yield
        return
    with optimized_compilation():
        yield


# The longest files first: pytest-xdist's `--dist loadfile` hands whole files to the workers in
# queue order, so a long file handed out last keeps one worker busy after the other has
# finished. Longest first (the LPT rule) leaves at most the last short file's time. xdist
# itself would sort the files by their number of tests (not their time): `--no-loadscope-reorder`
# in pyproject.toml keeps this order. One-core seconds per file (tests/profile_summary.py on
# 2026-12-24); files not listed (a few seconds each) keep their order after these.
_FILE_SECONDS = {
    "test_notebook_beating.py": 217,
    "test_limit_cycle.py": 195,
    "test_wall_model.py": 157,
    "test_notebooks_and_cli.py": 141,
    "test_fitting.py": 121,
    "test_active_axis.py": 97,
    "test_stability.py": 81,
    "test_wall.py": 77,
    "test_model.py": 71,
    "test_simulate.py": 69,
    "test_suspension.py": 68,
    "test_stage_tangents.py": 55,
    "test_cache.py": 47,
    "test_sweep.py": 45,
    "test_run_and_config.py": 45,
    "test_brownian.py": 31,
    "test_cycle_adjoint.py": 24,
    "test_hydrodynamics.py": 23,
    "test_fluctuations.py": 21,
    "test_rosenbrock.py": 17,
    "test_power.py": 14,
    "test_sharding.py": 13,
    "test_observables.py": 13,
    "test_ensemble.py": 12,
    "test_potentials_geometry.py": 11,
}


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: -_FILE_SECONDS.get(item.path.name, 0))


def pytest_unconfigure(config):
    if _CACHE_OWNED is not None:
        for _ in range(3):  # a process still writing an entry can make one attempt fail
            shutil.rmtree(_CACHE_OWNED, ignore_errors=True)
            if not os.path.exists(_CACHE_OWNED):
                break
        for name in (_CACHE_ENV, "JAX_COMPILATION_CACHE_DIR"):
            os.environ.pop(name, None)


def random_configuration(rng, n, a, min_sep, box=None):
    """`n` points in a cube, all pairwise distances > `min_sep` (rejection sampling)."""
    box = box if box is not None else 2.5 * min_sep * n ** (1 / 3)
    pts = []
    while len(pts) < n:
        x = rng.uniform(-box, box, size=3)
        if all(np.linalg.norm(x - p) > min_sep for p in pts):
            pts.append(x)
    return np.array(pts)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_traceless_symmetric(rng, n):
    m = rng.standard_normal((n, 3, 3))
    s = 0.5 * (m + m.transpose(0, 2, 1))
    return s - np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3)[None] / 3.0


def fd_jacobian(f, x, h=1e-6):
    """Central finite-difference Jacobian of `f` at `x`, shape `f(x).shape + x.shape`."""
    x = np.asarray(x)
    cols = []
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        cols.append(
            (np.asarray(f(jnp.asarray(x + e))) - np.asarray(f(jnp.asarray(x - e)))) / (2 * h)
        )
    return np.stack(cols, axis=-1).reshape(np.shape(f(jnp.asarray(x))) + x.shape)
