"""The baseline of the solve benchmarks: a filament integrated the way a PyStokes user would.

PyStokes 2.3.2's `unbounded.Rbm` kernels (`mobilityTT`, `propulsionT2s`; Cython, flat
`[x1..xN, y1..yN, z1..zN]` layouts) for the hydrodynamics; the forces of the potentials, the
tangents and the stresslets in plain NumPy; `scipy.integrate.solve_ivp(method="BDF")`, whose
Jacobian is by finite differences (3N right-hand sides each), for the time integration. A
tethered filament's pin reacts as in jaxfil: the force `F_c = -6 pi eta a V_1` on bead 1,
whose flow (one more `mobilityTT` call) is added to every bead's velocity.

The parameters are read from a `jaxfil.ActiveFilament` (free or tethered, full hydrodynamics,
tangent stresslets, no self-propulsion), and `check_against(fil, configurations)` compares the
right-hand side with `fil.velocity` before anything is timed.

PyStokes' kernels are OpenMP loops: `load_pystokes(threads)` sets OMP_NUM_THREADS before
PyStokes is imported (one thread is both the fastest at N <= 64 and the only choice that does
not fight XLA's thread pool in the same process).
"""

import os
import time

import numpy as np
from scipy.integrate import solve_ivp

pystokes = None


def load_pystokes(threads=1):
    """Import PyStokes with OpenMP limited to `threads` threads; None if it is not installed."""
    global pystokes
    os.environ["OMP_NUM_THREADS"] = str(threads)  # read by libgomp when PyStokes loads it
    try:
        import pystokes.unbounded as _unbounded  # noqa: F401
    except ImportError:
        return None
    import pystokes as _pystokes

    pystokes = _pystokes
    return pystokes


def to_flat(r):
    """(N, 3) -> PyStokes' flat (3N,) layout."""
    return np.ascontiguousarray(np.asarray(r, dtype=np.float64).T.ravel())


def from_flat(y, n):
    """PyStokes' flat (3N,) layout -> (N, 3)."""
    return np.asarray(y).reshape(3, n).T


def check_rhs(rhs, fil, configurations, rtol=1e-10):
    """Raise unless the flat right-hand side `rhs(t, y)` equals `fil.velocity` to `rtol` at
    each `(N, 3)` configuration of the dict `configurations` (name: positions); returns
    {name: largest difference relative to the largest velocity}."""
    import jax.numpy as jnp

    errors = {}
    for name, r in configurations.items():
        ours = from_flat(rhs(0.0, to_flat(r)), fil.n_beads)
        ref = np.asarray(fil.velocity(jnp.asarray(r)))
        errors[name] = float(np.abs(ours - ref).max() / np.abs(ref).max())
        if not errors[name] < rtol:
            raise AssertionError(
                f"PyStokes right-hand side differs from fil.velocity at {name}: relative "
                f"error {errors[name]:.3e} > {rtol:g}"
            )
    return errors


class PyStokesFilament:
    """The right-hand side of `fil` (a `jaxfil.ActiveFilament`) from PyStokes kernels and NumPy.

    `rhs(t, y)` takes and returns PyStokes' flat layout; `calls` counts its evaluations."""

    def __init__(self, fil):
        if pystokes is None:
            raise RuntimeError("call load_pystokes() first (PyStokes 2.3.2 must be installed)")
        if fil.boundary not in ("free", "tethered") or fil.hydrodynamics != "full":
            raise ValueError(f"free or tethered, full hydrodynamics only; got {fil.boundary!r}")
        if fil.motile or np.any(np.asarray(fil.tangential_force) != 0):
            raise ValueError("no self-propulsion or tangential forces in the PyStokes pipeline")
        if not np.allclose(np.asarray(fil.active_axis), [1.0, 0.0, 0.0]):
            raise ValueError("tangent stresslets only in the PyStokes pipeline")
        self.n = fil.n_beads
        self.tethered = fil.boundary == "tethered"
        scalar = lambda x: float(np.asarray(x))  # noqa: E731
        self.a, self.b0 = scalar(fil.bead_radius), scalar(fil.bond_length)
        self.k, self.kbar = scalar(fil.spring_constant), scalar(fil.bending_rigidity)
        self.eta = scalar(fil.viscosity)
        self.eps, self.sigma = scalar(fil.self_avoidance_strength), scalar(fil.self_avoidance_range)
        self.s0 = np.broadcast_to(np.asarray(fil.stresslet, dtype=np.float64), (self.n,))
        self.rbm = pystokes.unbounded.Rbm(radius=self.a, particles=self.n, viscosity=self.eta)
        self.calls = 0

    def forces(self, r):
        """-grad U of bonds, bending and WCA self-avoidance (|i - j| >= 2), (N, 3)."""
        n = self.n
        f = np.zeros_like(r)
        b = r[1:] - r[:-1]
        lb = np.linalg.norm(b, axis=1)
        bh = b / lb[:, None]
        gb = self.k * (lb - self.b0)[:, None] * bh  # dU/db of k/2 (|b| - b0)^2
        c = np.sum(bh[1:] * bh[:-1], axis=1)[:, None]  # kbar (1 - bh_i . bh_i+1)
        gb[:-1] -= self.kbar * (bh[1:] - c * bh[:-1]) / lb[:-1, None]
        gb[1:] -= self.kbar * (bh[:-1] - c * bh[1:]) / lb[1:, None]
        f[1:] -= gb
        f[:-1] += gb
        if self.eps > 0.0:
            i, j = np.triu_indices(n, k=2)
            d = r[i] - r[j]
            r2 = np.sum(d * d, axis=1)
            on = r2 < 2.0 ** (1.0 / 3.0) * self.sigma**2
            if np.any(on):
                i, j, d, r2 = i[on], j[on], d[on], r2[on]
                s6 = (self.sigma**2 / r2) ** 3
                fij = (24.0 * self.eps * (2.0 * s6 * s6 - s6) / r2)[:, None] * d
                np.add.at(f, i, fij)
                np.add.at(f, j, -fij)
        return f

    def rhs(self, t, y):
        """dy/dt in the flat layout (the form `solve_ivp` calls)."""
        self.calls += 1
        n = self.n
        r = y.reshape(3, n).T
        d = np.concatenate([r[1:2] - r[0:1], r[2:] - r[:-2], r[-1:] - r[-2:-1]])
        tt = d / np.linalg.norm(d, axis=1, keepdims=True)
        s = self.s0[:, None, None] * (tt[:, :, None] * tt[:, None, :] - np.eye(3) / 3.0)
        # PyStokes 2.3.2: V^(2s) = a s, with the opposite sign to Laskar & Adhikari
        packed = -self.a * np.concatenate(
            [s[:, 0, 0], s[:, 1, 1], s[:, 0, 1], s[:, 0, 2], s[:, 1, 2]]
        )
        v = np.zeros(3 * n)  # the kernels accumulate into v
        self.rbm.mobilityTT(v, y, to_flat(self.forces(r)))
        self.rbm.propulsionT2s(v, y, packed)
        if self.tethered:  # the pin's force on bead 1 and its flow
            fc = np.zeros((n, 3))
            fc[0] = -6.0 * np.pi * self.eta * self.a * v[[0, n, 2 * n]]
            self.rbm.mobilityTT(v, y, to_flat(fc))
            v[[0, n, 2 * n]] = 0.0
        return v

    def check_against(self, fil, configurations, rtol=1e-10):
        """`check_rhs` of this pipeline's right-hand side."""
        return check_rhs(self.rhs, fil, configurations, rtol)

    def solve(self, r0, ts, rtol, atol):
        """BDF from `r0` `(N, 3)` over the save times `ts`: (positions (len(ts), N, 3), seconds,
        stats). Raises if the solve fails."""
        self.calls = 0
        t0 = time.perf_counter()
        sol = solve_ivp(
            self.rhs, (ts[0], ts[-1]), to_flat(r0), method="BDF", t_eval=ts, rtol=rtol, atol=atol
        )
        seconds = time.perf_counter() - t0
        if not sol.success:
            raise RuntimeError(f"solve_ivp(BDF) failed: {sol.message}")
        positions = np.stack([from_flat(y, self.n) for y in sol.y.T])
        stats = dict(nfev=int(sol.nfev), njev=int(sol.njev), nlu=int(sol.nlu), calls=self.calls)
        return positions, seconds, stats
