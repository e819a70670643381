# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Cilia: an active filament standing on a no-slip wall, and the flux it pumps
#
# A clamped active filament whose first bond stands on a plane no-slip wall is a minimal
# cilium. `ActiveFilament(fluid="wall")` moves it with Blake's image system (the kernels of
# `jaxfil.wall`), holds its beads off the wall with a WCA repulsion, and solves the pin's
# force with the wall's mobility. Above a threshold activity (A_c = 64.8 at N = 32 with its base
# at 3a, against 52.4 in the unbounded fluid: `experiments/cilium_threshold.py`) the straight
# cilium beats.
#
# What a cilium does for its host is pump fluid. The flow of a force parallel to the wall
# decays only as 1/r^2, so a finite volume flux crosses every half-plane standing on the wall,
# the same for all of them: for a Stokeslet at height h it is F h / (pi eta) (Liron 1978), and
# the filament's stresslets add 28 a^3/3 e.s.z each (`jaxfil.wall.volume_flux`,
# `ActiveFilament.volume_flux`; checked against quadrature of the flow to 1e-13).
#
# This notebook:
# 1. builds a cilium tilted from the wall normal, bends it by a short run, and draws the flow
#    it drives in its plane;
# 2. computes the instantaneous pumped flux two ways (closed form, and quadrature of the flow
#    over a half-plane beside it);
# 3. asks a differentiable question: which beads' activity drives the pumping? The gradient
#    of the flux with respect to the per-bead activity profile, `jax.jacfwd` (one tangent per
#    bead), checked against central differences. This is the sensitivity at a frozen shape
#    (the stresslets' and the pin's direct response), the first term of the derivative of the
#    beat's mean flux; the shape's own response needs derivatives through the beat's solve.
#
# **Full mode** (default): N = 32 above threshold (A_s = 100), run onto its beat (about 10
# minutes on one core), the mean flux over the whole periods of the late run and the frozen
# shape sensitivity averaged over the beat. **Test mode** (`JAXFIL_TEST_MODE=1`): N = 8, a
# short run, the snapshot computations only.

# %%
import math
import os
import time

import diffrax
import jax
import jax.numpy as jnp
import matplotlib

if os.environ.get("JAXFIL_TEST_MODE"):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

TEST_MODE = bool(os.environ.get("JAXFIL_TEST_MODE"))
OUT = os.environ.get("JAXFIL_NOTEBOOK_OUTPUT", ".")
T0 = time.perf_counter()
TILT = math.radians(45.0)  # of the clamped first bond from the wall normal, towards +x
HEIGHT = 3.0  # of the base bead above the wall (bead radii)
E_X = (1.0, 0.0, 0.0)  # the flux's direction: through half-planes x = const

if TEST_MODE:
    N, A_S, T_RUN = 8, 100.0, 200.0
else:
    N, A_S, T_RUN = 32, 100.0, 2e7
DIRECTION = (math.sin(TILT), 0.0, math.cos(TILT))


def cilium(profile=None):
    """The cilium at activity number A_S, or with the per-bead stresslet `profile` (N,)."""
    fil = jaxfil.ActiveFilament.from_activity_number(
        A_S, n_beads=N, boundary="clamped", fluid="wall", clamp_direction=DIRECTION
    )
    return fil if profile is None else jaxfil.with_parameters(fil, stresslet=profile)


FIL = cilium()
S0 = float(FIL.stresslet)
d = np.asarray(DIRECTION)
kick = np.r_[0.0, 0.0, 0.05 * np.sin(np.arange(2, N))][:, None] * np.array(
    [math.cos(TILT), 0.0, -math.sin(TILT)]
)
R_START = jnp.asarray(np.array([0.0, 0.0, HEIGHT]) + 4.0 * np.arange(N)[:, None] * d + kick)
print(f"N = {N}, A_s = {A_S}, s0 = {S0:.5g}, tilt {math.degrees(TILT):.0f} deg")

# %% [markdown]
# ## 1. A bent cilium and its flow
#
# Test mode bends the tilted cilium by a short explicit run; full mode runs it onto its beat
# (the default Rosenbrock solve with the wall's exact Jacobian).

# %%
solver = diffrax.Tsit5() if TEST_MODE else None
n_saves = 11 if TEST_MODE else 801
run = jaxfil.simulate(
    FIL, R_START, T_RUN, n_saves=n_saves, solver=solver, rtol=1e-7, atol=1e-9, max_steps=400_000
)
frames = np.asarray(run.positions)
R = run.positions[-1]
print(
    f"run to t = {T_RUN:g}: {int(run.stats['num_steps'])} steps, lowest bead at "
    f"z = {frames[..., 2].min():.3f}  ({time.perf_counter() - T0:.0f} s so far)"
)

n_grid = 21 if TEST_MODE else 41
x = np.linspace(-40.0, 40.0 + 4.0 * N * math.sin(TILT), n_grid)
z = np.linspace(0.0, 12.0 + 4.0 * N * math.cos(TILT), (3 * n_grid) // 4)
X, Z = np.meshgrid(x, z)
grid = jnp.asarray(np.c_[X.ravel(), np.zeros(X.size), Z.ravel()])
u = np.asarray(FIL.flow(R, grid)).reshape(*X.shape, 3)
fig, ax = plt.subplots(figsize=(6, 5))
ax.streamplot(
    X, Z, u[..., 0], u[..., 2], density=1.2, color=np.hypot(u[..., 0], u[..., 2]), cmap="viridis"
)
ax.plot(R[:, 0], R[:, 2], "o-", color="C3", ms=3)
ax.axhline(0.0, color="k", lw=3)
ax.set_aspect("equal")
ax.set_xlabel("x / a")
ax.set_ylabel("z / a")
ax.set_title("flow in the cilium's plane (y = 0)")
fig.tight_layout()
fig.savefig(os.path.join(OUT, "notebook06_flow.png"), dpi=110)

# %% [markdown]
# ## 2. The pumped flux, two ways
#
# The closed form from the filament's forces (the pin's included) and stresslets, against
# Gauss-Legendre quadrature of the flow's x component over the half-plane x = c beyond the
# cilium (polar coordinates about its foot, the radius mapped onto [0, 1)).

# %%
Q = float(FIL.volume_flux(R, E_X))


def half_plane_flux(fil, r, c, n_rho=140, n_phi=84, scale=20.0):
    t, wt = np.polynomial.legendre.leggauss(n_rho)
    t, wt = 0.5 * (t + 1), 0.5 * wt
    rho, drho = scale * t / (1 - t), scale * wt / (1 - t) ** 2
    phi, wp = np.polynomial.legendre.leggauss(n_phi)
    phi, wp = 0.5 * np.pi * (phi + 1), 0.5 * np.pi * wp
    rr, pp = np.meshgrid(rho, phi, indexing="ij")
    pts = np.c_[np.full(rr.size, c), (rr * np.cos(pp)).ravel(), (rr * np.sin(pp)).ravel()]
    ux = np.asarray(fil.flow(r, jnp.asarray(pts)))[:, 0].reshape(rr.shape)
    return float(np.sum(ux * rr * drho[:, None] * wp[None, :]))


# the plane half a contour length beyond the cilium, the radial map on the same scale: the
# near field's structure is then smooth on the grid (a plane a few radii from the tip
# resolves it to 2e-4 only)
length = 4.0 * (N - 1)
c = float(np.max(np.asarray(R[:, 0]))) + 0.5 * length
Q_quad = half_plane_flux(FIL, R, c, scale=max(20.0, length))
print(
    f"pumped flux Q = {Q:.10g}; quadrature over x = {c:.1f}: {Q_quad:.10g} "
    f"(relative difference {abs(Q_quad / Q - 1):.1e})"
)
assert abs(Q_quad / Q - 1) < 1e-8

# %% [markdown]
# ## 3. Which beads' activity pumps?
#
# `jax.jacfwd` of the flux with respect to the stresslet profile s0(n) at the frozen shape:
# N forward tangents through the forces, the pin's wall solve and the stresslets; two entries
# checked by central differences.

# %%
profile0 = jnp.full(N, S0)


def flux_of_profile(profile, r):
    return cilium(profile).volume_flux(r, E_X)


sens = np.asarray(jax.jit(jax.jacfwd(flux_of_profile))(profile0, R))
h = 1e-6 * S0
for n in (1, N - 1):
    e = jnp.zeros(N).at[n].set(h)
    fd = (float(flux_of_profile(profile0 + e, R)) - float(flux_of_profile(profile0 - e, R))) / (
        2 * h
    )
    print(f"dQ/ds0_{n + 1}: forward mode {sens[n]:.8g}, central differences {fd:.8g}")
    assert abs(sens[n] - fd) < 1e-6 * np.abs(sens).max()
# the flux is linear in the stresslets at a frozen shape, but the pin's force also responds
print(
    f"sum_n s0 dQ/ds0_n = {float(sens @ profile0):.6g} against Q = {Q:.6g} "
    "(the rest is the potential forces' share)"
)

if not TEST_MODE:
    # the beat: its period from the late half, the mean flux over its whole periods, and the
    # frozen-shape sensitivity averaged over them
    half = len(frames) // 2
    state = jaxfil.classify_run(FIL, run.t[half:], run.positions[half:])
    print(state)
    ts = np.asarray(run.t)
    q_t = np.array([float(FIL.volume_flux(jnp.asarray(r), E_X)) for r in frames])
    if math.isfinite(state.period):
        n_per = int((ts[-1] - ts[half]) // state.period)
        sel = ts >= ts[-1] - n_per * state.period
        mean_q = np.trapezoid(q_t[sel], ts[sel]) / (ts[sel][-1] - ts[sel][0])
        print(f"mean pumped flux over {n_per} periods: {mean_q:.5g} (a^3 per unit time)")
        jac = jax.jit(jax.vmap(jax.jacfwd(flux_of_profile), in_axes=(None, 0)))
        sens = np.trapezoid(np.asarray(jac(profile0, run.positions[sel])), ts[sel], axis=0) / (
            ts[sel][-1] - ts[sel][0]
        )

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(np.arange(1, N + 1), sens, "o-")
ax.axhline(0.0, color="k", lw=0.5)
ax.set_xlabel("bead n (1 = base)")
ax.set_ylabel(r"$\partial Q / \partial s_{0,n}$ (frozen shape)")
ax.set_title("where activity pumps" + ("" if TEST_MODE else ", averaged over the beat"))
fig.tight_layout()
fig.savefig(os.path.join(OUT, "notebook06_sensitivity.png"), dpi=110)
print(f"done in {time.perf_counter() - T0:.0f} s")
