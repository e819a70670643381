"""Timing helpers shared by the benchmark scripts (compiled beforehand, best of a few calls)."""

import time

import jax
import jax.numpy as jnp
import numpy as np


def best_of(fn, arg, repeats=3):
    """Seconds of the fastest of `repeats` calls of `fn(arg)`, after one call to compile it."""
    jax.block_until_ready(fn(arg))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        best = min(best, time.perf_counter() - t0)
    return best


def per_call(fn, arg, loops=200):
    """Seconds per call of `fn(arg)` inside one compiled loop of `loops` calls (best of 3).

    Each call's argument depends on the last result by a negligible amount, so that XLA can
    neither hoist the call out of the loop nor overlap the calls."""

    def loop(x):
        def body(i, acc):
            return acc + 1e-30 * jnp.sum(fn(x + 1e-12 * acc.ravel()[0]))

        return jax.lax.fori_loop(0, loops, body, jnp.zeros_like(x))

    return best_of(jax.jit(loop), arg) / loops


def timings(fn, repeats):
    """Wall times (s) of `repeats` calls of `fn()` (any Python callable: a host-side pipeline)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return np.array(out)


def host_per_call(fn, repeats, inner):
    """Seconds per call of `fn()`, for `repeats` batches of `inner` calls each, `(repeats,)`."""

    def batch():
        for _ in range(inner):
            fn()

    return timings(batch, repeats) / inner
