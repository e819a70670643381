"""JAX's persistent compilation cache in a per-user directory (on by default), and a meter of
the time a block of code spends compiling.

Every new Python process compiles its programs again: for `jaxfil run` that is seconds per
shape and model options. With the persistent cache a program compiled once (same shapes, same
options, same JAX and XLA build) is loaded from disk by later processes instead.
"""

import dataclasses
import functools
import hashlib
import importlib.metadata
import os
import pathlib
import sys
import warnings

import equinox as eqx
import jax
import numpy as np
from jax import monitoring

__all__ = ["CompileTime", "compilation_cache_dir", "default_cache_dir", "enable_compilation_cache"]

EXPORTED = "jaxfil-exported"
"""Subdirectory of the compilation cache holding traced and lowered programs (`call_stored`)."""

MAX_EXPORTED = 256
"""Most programs kept in `EXPORTED` (~0.1 MB each); the least recently written go first."""

ENV = "JAXFIL_COMPILATION_CACHE"
"""Environment variable: `off` (or `0`, `false`, `no`) disables the cache that `import jaxfil`
turns on; any other value is the directory to use."""

MAX_BYTES = 2 * 1024**3
"""Size limit of the cache directory that jaxfil sets up (least recently used entries go)."""

MIN_COMPILE_SECONDS = 0.05
"""Programs that compile faster than this are not written (JAX's own default is 1 s, which
would leave the few dozen small programs of a run to be compiled again every time)."""

_OFF = ("off", "0", "false", "no")


def default_cache_dir() -> pathlib.Path:
    """The per-user cache directory: `$XDG_CACHE_HOME/jaxfil/xla` (`~/.cache/jaxfil/xla` when
    unset) on Linux and other Unix, `~/Library/Caches/jaxfil/xla` on macOS,
    `%LOCALAPPDATA%\\jaxfil\\xla` on Windows."""
    if sys.platform == "darwin":
        base = pathlib.Path.home() / "Library" / "Caches"
    elif sys.platform == "win32":
        local = os.environ.get("LOCALAPPDATA")
        base = pathlib.Path(local) if local else pathlib.Path.home() / "AppData" / "Local"
    else:
        base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return base / "jaxfil" / "xla"


def _config(name):
    try:
        return getattr(jax.config, name)  # options with a context manager
    except AttributeError:
        return jax.config.read(name)


def compilation_cache_dir() -> pathlib.Path | None:
    """The directory of JAX's persistent compilation cache in this process, or `None` when the
    cache is off."""
    if not _config("jax_enable_compilation_cache"):
        return None
    path = _config("jax_compilation_cache_dir")
    return None if path is None else pathlib.Path(path)


def enable_compilation_cache(path: str | os.PathLike | None = None) -> pathlib.Path | None:
    """Turn on JAX's persistent compilation cache (`import jaxfil` calls this).

    **Arguments:**

    - `path`: the cache directory. `None` (the default): keep a directory that JAX has already
      been given (`JAX_COMPILATION_CACHE_DIR` or `jax.config.update("jax_compilation_cache_dir",
      ...)`, so a user's own setting always wins); otherwise `$JAXFIL_COMPILATION_CACHE` if it
      names a directory, otherwise `default_cache_dir()`.

    When jaxfil chooses the directory it also limits its size to `MAX_BYTES` (least recently
    used entries are evicted) and writes programs that take longer than
    `MIN_COMPILE_SECONDS` to compile, unless JAX's own `JAX_COMPILATION_CACHE_MAX_SIZE` or
    `JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS` are set. `JAXFIL_COMPILATION_CACHE=off`
    disables all of this, and so does `jax.config.update("jax_enable_compilation_cache",
    False)` before the first compilation (the `--no-compilation-cache` option of the command
    line). JAX decides at its first compilation in a process whether the cache is used, so
    this must run before it.

    **Returns:** the directory in use, or `None` when the cache is off (also when the directory
    cannot be created: a warning says why).
    """
    env = os.environ.get(ENV, "").strip()
    if path is None and env.lower() in _OFF:
        return None
    if path is None and _config("jax_compilation_cache_dir") is not None:
        return compilation_cache_dir()
    target = pathlib.Path(path if path is not None else env or default_cache_dir()).expanduser()
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        warnings.warn(
            f"jaxfil: no persistent compilation cache ({e}); set {ENV} to a writable "
            f"directory, or to 'off'.",
            stacklevel=2,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", str(target))
    # jaxfil's limits, unless the user set JAX's own (their environment variables)
    if "JAX_COMPILATION_CACHE_MAX_SIZE" not in os.environ:
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return target


@dataclasses.dataclass
class CompileTime:
    """Seconds spent compiling inside a `with CompileTime() as t:` block, from JAX's own events.

    **Fields:** `tracing`, `lowering` (to MLIR) and `xla` (XLA compiling a program, or loading
    it from the persistent cache) in seconds; `programs` the number of programs compiled or
    loaded, `loaded` how many of them came from the cache. `total` (property) is the sum of the
    times.
    """

    tracing: float = 0.0
    lowering: float = 0.0
    xla: float = 0.0
    programs: int = 0
    loaded: int = 0

    _EVENTS = {
        "/jax/core/compile/jaxpr_trace_duration": "tracing",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
        # around the compilation or the cache read of each program
        "/jax/core/compile/backend_compile_duration": "xla",
    }

    @property
    def total(self) -> float:
        return self.tracing + self.lowering + self.xla

    def _on_duration(self, event, duration, **kwargs):
        field = self._EVENTS.get(event)
        if field is not None:
            setattr(self, field, getattr(self, field) + duration)
            self.programs += field == "xla"

    def _on_event(self, event, **kwargs):
        self.loaded += event == "/jax/compilation_cache/cache_hits"

    def __enter__(self):
        monitoring.register_event_duration_secs_listener(self._on_duration)
        monitoring.register_event_listener(self._on_event)
        return self

    def __exit__(self, *exc):
        monitoring.unregister_event_duration_listener(self._on_duration)
        monitoring.unregister_event_listener(self._on_event)
        return False

    def summary(self) -> str:
        """One line: the total, its parts, and how many programs came from the cache."""
        where = compilation_cache_dir()
        cache = (
            f"{self.loaded} of {self.programs} programs loaded from the cache in {where}"
            if where is not None
            else f"{self.programs} programs, persistent compilation cache off"
        )
        return (
            f"compilation {self.total:.1f} s (tracing {self.tracing:.1f} s, lowering "
            f"{self.lowering:.1f} s, XLA {self.xla:.1f} s; {cache})"
        )


# ---------------------------------------------------------------------------------------------
# Traced and lowered programs kept on disk (`jax.export`): a second process skips tracing too.


@functools.cache
def _code_digest() -> str:
    """A digest of what decides the traced program: jaxfil's own source files and the versions
    of JAX and the libraries it traces through. A changed file or version is a new key."""
    h = hashlib.sha256()
    for path in sorted(pathlib.Path(__file__).parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    for dist in ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix"):
        try:
            h.update(f"{dist}={importlib.metadata.version(dist)}".encode())
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            h.update(f"{dist}=?".encode())
    return h.hexdigest()


def _program_key(name, dynamic, static):
    """The key of `name` at these arguments: the static part's structure and values, the array
    leaves' shapes and dtypes; `None` when the static part has no faithful text (an object
    printed with its address would be a new key in every process)."""
    static_leaves = jax.tree_util.tree_leaves(static)
    text = repr(
        (
            name,
            str(jax.tree_util.tree_structure(static)),
            static_leaves,
            str(jax.tree_util.tree_structure(dynamic)),
            [
                (np.shape(x), str(jax.numpy.result_type(x)), getattr(x, "weak_type", False))
                for x in jax.tree_util.tree_leaves(dynamic)
            ],
            bool(_config("jax_enable_x64")),
            str(_config("jax_default_matmul_precision")),
            jax.default_backend(),
        )
    )
    if " at 0x" in text:
        return None
    return hashlib.sha256((_code_digest() + text).encode()).hexdigest()


_IN_PROCESS: dict = {}  # key -> the jitted call of its jax.export.Exported, or None (not exported)


def call_stored(name: str, fn, *args):
    """`fn(*args)`, with the traced and lowered program of `fn` kept in the compilation cache
    directory (`jax.export`), so that a later process at the same static arguments, shapes
    and dtypes loads it instead of tracing it again (and JAX's persistent cache then loads its
    compiled form).

    **Arguments:**

    - `name`: a name for the program (part of its key).
    - `fn`: a function of `args` (array leaves traced, everything else static) returning a
      pytree of arrays, dicts, lists and tuples only; no host callbacks (a program that cannot
      be exported is called directly).
    - `args`: its arguments, on concrete values.

    Without a persistent compilation cache (`compilation_cache_dir()` is `None`), when the
    static arguments have no faithful text, or when the export fails, this is `fn(*args)`
    (jit `fn`'s own work, so that its compiled program is kept in the process): the same
    values either way. Keys include a digest of jaxfil's source files and the versions of
    JAX, diffrax, equinox, lineax and optimistix; at most `MAX_EXPORTED` programs are kept.
    """
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, dyn_tree = jax.tree_util.tree_flatten(dynamic)

    def flat_fn(*flat):
        return fn(*eqx.combine(jax.tree_util.tree_unflatten(dyn_tree, flat), static))

    where = compilation_cache_dir()
    key = None if where is None else _program_key(name, dynamic, static)
    if key is None:
        return fn(*args)
    if key not in _IN_PROCESS:
        _IN_PROCESS[key] = _load_or_export(where / EXPORTED / f"{key}.jaxexport", flat_fn, leaves)
    call = _IN_PROCESS[key]
    if call is None:
        return fn(*args)
    # An array committed to a device lowers a call with its sharding, a program of its own:
    # pass every leaf uncommitted, and return uncommitted arrays, as `jax.jit(fn)` would for
    # uncommitted arguments (an exported call commits its outputs, and a caller feeding them to
    # its own jitted function beside uncommitted values would compile that function twice).
    out = call(*(np.asarray(x) if getattr(x, "committed", False) else x for x in leaves))
    return jax.tree_util.tree_map(lambda a: jax.numpy.asarray(np.asarray(a)), out)


def _load_or_export(path, flat_fn, leaves):
    """The jitted call of the stored program at `path`, or of a new export of `flat_fn` written
    there; `None` when `flat_fn` cannot be exported (e.g. it has host callbacks)."""
    from jax import export

    if path.exists():
        try:
            return jax.jit(export.deserialize(bytearray(path.read_bytes())).call)
        except Exception:  # noqa: BLE001 - a damaged or foreign file: export afresh
            pass
    try:
        exported = export.export(jax.jit(flat_fn))(*leaves)
    except Exception:  # noqa: BLE001 - not exportable: the caller compiles it directly
        return None
    try:
        data = exported.serialize()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
        stored = sorted(path.parent.glob("*.jaxexport"), key=lambda p: p.stat().st_mtime)
        for old in stored[:-MAX_EXPORTED]:
            old.unlink(missing_ok=True)
    except (OSError, ImportError):  # read-only cache, or no `flatbuffers`: this process only
        pass
    return jax.jit(exported.call)
