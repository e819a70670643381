"""Trace-time argument checks shared by the public functions.

Shapes are always static under `jit`, so shape errors are raised as `ValueError` while tracing.
Values are checked only when they are concrete (Python or NumPy numbers, or JAX arrays outside a
trace); traced values are left to `eqx.error_if` checks in the model.
"""

import math

import jax
import numpy as np


def is_concrete(x) -> bool:
    """Whether `x` holds a value known now (not a tracer inside `jit`, `grad` or `vmap`)."""
    leaves = jax.tree_util.tree_leaves(x)
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)


def check_positions(name: str, x, *, n: int | None = None) -> None:
    """Raise `ValueError` unless `x` has shape `(n, 3)` (any `n` when `n is None`)."""
    shape = np.shape(x)
    if len(shape) != 2 or shape[1] != 3:
        raise ValueError(f"`{name}` must have shape (N, 3), one row per point; got shape {shape}.")
    if n is not None and shape[0] != n:
        raise ValueError(f"`{name}` must have shape ({n}, 3); got shape {shape}.")
    if is_concrete(x) and not np.all(np.isfinite(np.asarray(x))):
        raise ValueError(f"`{name}` contains non-finite values (NaN or inf).")


def check_same_rows(name: str, x, like_name: str, like, trailing: tuple[int, ...]) -> None:
    """Raise `ValueError` unless `x` has shape `(len(like),) + trailing`."""
    want = (np.shape(like)[0], *trailing)
    if tuple(np.shape(x)) != want:
        raise ValueError(
            f"`{name}` must have shape {want} (one row per bead of `{like_name}`); "
            f"got shape {tuple(np.shape(x))}."
        )


def check_positive(name: str, value, *, allow_zero: bool = False) -> None:
    """Raise `ValueError` unless a concrete scalar `value` is finite and positive."""
    if np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be a scalar; got shape {np.shape(value)}.")
    if not is_concrete(value):
        return
    v = float(value)
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"`{name}` must be finite and {bound}; got {v!r}.")
