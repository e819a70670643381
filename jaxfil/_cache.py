"""JAX's persistent compilation cache in a per-user directory (on by default), and a meter of
the time a block of code spends compiling.

Every new Python process compiles its programs again: for `jaxfil run` that is seconds per
shape and model options. With the persistent cache a program compiled once (same shapes, same
options, same JAX and XLA build) is loaded from disk by later processes instead.
"""

import dataclasses
import os
import pathlib
import sys
import warnings

import jax
from jax import monitoring

__all__ = ["CompileTime", "compilation_cache_dir", "default_cache_dir", "enable_compilation_cache"]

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
