# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # When does an active filament buckle? Automatic linear-stability scans
#
# A straight filament of extensile force dipoles ($s_0 > 0$) in a Stokes fluid is a stationary
# state: by symmetry every force, tangent and stresslet lies along its axis, so it only
# stretches. Whether it *stays* straight is a question for the linearised dynamics
# $\delta\dot{\mathbf{R}} = \mathbf{J}\,\delta\mathbf{R}$ about that state. Bending rigidity
# $\kappa$ straightens any bend; the active flow of a bent filament bends it further. The
# competition is measured by the activity number
#
# $$\mathcal{A}_s = \frac{L s_0}{\kappa}, \qquad L = (N-1) b_0, \quad \kappa = \bar\kappa/b_0,$$
#
# and above a threshold $\mathcal{A}_c$ the straight state is unstable (Laskar & Adhikari 2015,
# Sec. V and Fig. 5). The destabilising part is purely **hydrodynamic**: a stresslet on a sphere
# moves *other* spheres (through the flow it makes) but, by symmetry, not itself, so with local
# drag only the activity drops out of the dynamics altogether and nothing ever buckles.
#
# This notebook lets jaxfil do the whole analysis automatically, with exact Jacobians and
# no finite-difference bookkeeping:
#
# 1. scan the spectrum of the straight state over $\mathcal{A}_s$ (one compiled, vmapped call) for
#    free, tethered and clamped filaments;
# 2. locate $\mathcal{A}_c$ by root finding and classify the bifurcation (a real eigenvalue
#    crossing, or a complex pair: Hopf);
# 3. look at the unstable mode;
# 4. differentiate $\mathcal{A}_c$ with respect to the parameters by the implicit function
#    theorem, and check it against finite differences of two threshold solves;
# 5. switch hydrodynamics off.
#
# Set `JAXFIL_TEST_MODE=1` to run it at reduced size (the test suite does): a short filament and
# the clamped filament only, since compilation dominates at small sizes.

# %%
import os
import time

import equinox as eqx
import jax.numpy as jnp
import matplotlib

if os.environ.get("JAXFIL_TEST_MODE"):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

TEST_MODE = bool(os.environ.get("JAXFIL_TEST_MODE"))
OUT = os.environ.get("JAXFIL_NOTEBOOK_OUTPUT", ".")
N = 12 if TEST_MODE else 32
BOUNDARIES = ("clamped",) if TEST_MODE else ("free", "tethered", "clamped")
A_MAX = 400.0 if TEST_MODE else 150.0  # upper end of the A_s scans
N_SCAN = 9 if TEST_MODE else 41  # odd, so that a scan centred on A_c contains it
RTOL = 1e-10  # relative accuracy of the threshold in s0 (tight enough for finite differences)
T0 = time.perf_counter()


def filament(boundary, hydrodynamics="full", **kwargs):
    """The paper's parameters (a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6); s0 set by the scan."""
    return jaxfil.ActiveFilament(
        n_beads=N, boundary=boundary, hydrodynamics=hydrodynamics, stresslet=0.0, **kwargs
    )


fils = {b: filament(b) for b in BOUNDARIES}
local = {b: filament(b, "local") for b in BOUNDARIES}
print(f"N = {N}, L = {float(fils[BOUNDARIES[0]].contour_length)}, boundaries {BOUNDARIES}")

# %% [markdown]
# ## 1. Spectra over the activity number
#
# `jaxfil.scan` solves the straight stationary state at every $\mathcal{A}_s$ (a Newton solve in
# the $N$ axial coordinates: the extensile filament stretches non-uniformly), builds the exact
# Jacobian there and returns the eigenvalues of its transverse (bending) block, with the rigid
# zero modes (translations and rotations that map stationary states to stationary states)
# projected out, not cut off by magnitude. The $y$ and $z$ bending blocks are identical, so
# each eigenvalue below is doubly degenerate in 3D. The same scan with local drag only is drawn
# dashed.

# %%
a_s = np.linspace(0.0, A_MAX, N_SCAN)
scans = {b: jaxfil.scan(fils[b], a_s) for b in BOUNDARIES}
scans_local = {b: jaxfil.scan(local[b], a_s) for b in BOUNDARIES}
for b in BOUNDARIES:
    res = scans[b]
    # the stationary states are solved to round-off, and the axial (stretching) block is stable
    assert float(jnp.max(res.residuals)) < 1e-10, b
    assert float(jnp.max(res.longitudinal_max)) < 0.0, b
    g = np.asarray(jnp.max(res.eigenvalues.real, axis=1))
    print(
        f"{b:9s} largest transverse growth rate at A_s = 0 and {A_MAX:g}: {g[0]:+.3e} {g[-1]:+.3e}"
    )

# %% [markdown]
# ## 2. The threshold, found automatically
#
# `stability_threshold` brackets the first sign change of the largest growth rate on a scan and
# refines it by regula falsi (Illinois) to `rtol` in $s_0$. The crossing eigenvalue tells the
# kind of bifurcation: real for free and tethered filaments, a complex-conjugate pair for the
# clamped one, which therefore starts to *oscillate* at threshold, with angular frequency
# $\omega_c = \operatorname{Im}\lambda_c$ (a Hopf bifurcation, the beating of clamped active
# filaments, Laskar et al. 2013). Using the same number of scan points as above reuses the
# compiled scan.

# %%
thresholds = {}
for b in BOUNDARIES:
    th = jaxfil.stability_threshold(fils[b], (0.0, A_MAX), n_scan=N_SCAN, rtol=RTOL)
    thresholds[b] = th
    lam = th.eigenvalue
    print(
        f"{b:9s} A_c = {th.activity_number:.8f}  s0_c = {th.stresslet:.6e}  {th.kind:6s} "
        f"{th.symmetry:9s} lambda_c = {lam.real:+.1e} {lam.imag:+.4e}i"
    )
    assert np.isfinite(th.activity_number) and 0.0 < th.activity_number < A_MAX, b
    # at threshold the leading real part vanishes, relative to the scale of the growth rates
    scale = float(jnp.max(jnp.abs(scans[b].eigenvalues[:, 0].real)))
    assert abs(th.growth_rate) < 1e-8 * scale, (b, th.growth_rate)
    # the sign change is where the scan says it is
    g = np.asarray(jnp.max(scans[b].eigenvalues.real, axis=1))
    i = np.searchsorted(a_s, th.activity_number)
    assert g[i - 1] < 0.0 <= g[i], b
    assert th.kind == ("hopf" if b == "clamped" else "simple"), (b, th.kind)
    if b == "free":
        assert th.symmetry == "symmetric"  # the C-shaped mode of the paper's Fig. 3a
    if N == 32:  # the README's table of A_c (experiments/fig5_stability.py), 2 decimals
        assert (
            abs(th.activity_number - {"free": 70.05, "tethered": 27.79, "clamped": 52.36}[b]) < 5e-3
        )
    if b == "clamped":
        print(f"          Hopf period 2 pi / omega_c = {2 * np.pi / abs(lam.imag):.4g}")

# %%
fig, axes = plt.subplots(2, len(BOUNDARIES), figsize=(4.2 * len(BOUNDARIES), 6.5), squeeze=False)
for j, b in enumerate(BOUNDARIES):
    w = np.asarray(scans[b].eigenvalues)
    w_loc = np.asarray(scans_local[b].eigenvalues)
    top, bottom = axes[0, j], axes[1, j]
    for k in range(4):
        top.plot(a_s, w[:, k].real, "-o", ms=3, color=f"C{k}", label=f"mode {k + 1}")
        bottom.plot(a_s, w[:, k].imag, "-o", ms=3, color=f"C{k}")
    top.plot(a_s, w_loc[:, 0].real, "k--", lw=1, label="local drag only")
    for ax in (top, bottom):
        ax.axvline(thresholds[b].activity_number, color="0.5", lw=0.8, ls=":")
        ax.axhline(0.0, color="k", lw=0.5)
    # zoom on the two slowest modes, where the action is
    lo = min(w[:, :2].real.min(), w_loc[:, 0].real.min())
    top.set_ylim(1.3 * lo, max(0.3 * abs(lo), 1.3 * w[:, 0].real.max()))
    top.set_title(f"{b}, N = {N}: $\\mathcal{{A}}_c$ = {thresholds[b].activity_number:.2f}")
    top.set_ylabel(r"Re $\lambda$")
    bottom.set_ylabel(r"Im $\lambda$")
    bottom.set_xlabel(r"$\mathcal{A}_s = L s_0/\kappa$")
axes[0, 0].legend(fontsize=7)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "02_growth_rates.png"), dpi=110)

# %% [markdown]
# The growth rates are tiny (the straight filament relaxes on the slow bending time scale,
# $\sim 10^{-5}$ here, against $\sim 1$ for the springs). For the clamped filament the two
# slowest bending modes first meet on the real axis (at $\mathcal{A}_s \approx 25$ for $N = 32$)
# and leave it as a complex-conjugate pair, still stable; only later does the pair cross into
# the right half-plane.
#
# ### Zooming in: how the eigenvalues cross
#
# A scan centred on $\mathcal{A}_c$ shows the leading eigenvalues moving in the complex plane.
# A simple bifurcation crosses the imaginary axis at the origin; the clamped filament's pair
# crosses it at $\pm i\omega_c$. The middle point of the scan is the threshold itself.

# %%
fig, axes = plt.subplots(1, len(BOUNDARIES), figsize=(4.2 * len(BOUNDARIES), 3.8), squeeze=False)
for j, b in enumerate(BOUNDARIES):
    a_c = thresholds[b].activity_number
    zoom = np.linspace(0.8 * a_c, 1.2 * a_c, N_SCAN)
    w = np.asarray(jaxfil.scan(fils[b], zoom).eigenvalues)
    mid = N_SCAN // 2
    assert abs(w[mid, 0].real) < 1e-6 * abs(w[0, 0].real), b  # the middle point is A_c
    assert w[0, 0].real < 0.0 < w[-1, 0].real, b
    ax = axes[0, j]
    window = 1.5 * np.abs(w[:, 0].real).max()
    near = w[:, :6].real >= -window  # the eigenvalues in view: the leading one or pair
    sc = ax.scatter(
        w[:, :6].real[near], w[:, :6].imag[near], c=np.repeat(zoom, 6).reshape(-1, 6)[near], s=14
    )
    ax.plot(w[mid, :2].real, w[mid, :2].imag, "rx", ms=8, label=r"at $\mathcal{A}_c$")
    ax.set_xlim(-window, window)
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_xlabel(r"Re $\lambda$")
    ax.set_ylabel(r"Im $\lambda$")
    ax.set_title(f"{b}: {thresholds[b].kind}")
    ax.legend(fontsize=7)
    fig.colorbar(sc, ax=ax, label=r"$\mathcal{A}_s$")
fig.tight_layout()
fig.savefig(os.path.join(OUT, "02_eigenvalue_crossing.png"), dpi=110)

# %% [markdown]
# ## 3. The unstable mode
#
# `Threshold.mode` is the transverse displacement of each bead in the crossing eigenvector. The
# free filament buckles into a symmetric C; the tethered one is pinned at bead 1 and bends
# most at its free end. For the clamped filament the eigenvector is complex,
# $\delta y_n(t) \propto \operatorname{Re}[\,u_n e^{i\omega_c t}]$: not a standing buckle, its
# nodes move along the filament over a period. We rebuild it here with NumPy from the exact
# Jacobian (`jaxfil.jacobian`) of the threshold state, which also checks the threshold's
# eigenvalue.


# %%
@eqx.filter_jit
def stationary_jacobian(fil):
    """The exact 3N x 3N Jacobian at the straight stationary state (one compiled call)."""
    return jaxfil.jacobian(fil, jaxfil.straight_stationary_state(fil).positions)


fig, axes = plt.subplots(1, len(BOUNDARIES), figsize=(4.2 * len(BOUNDARIES), 3.5), squeeze=False)
for j, b in enumerate(BOUNDARIES):
    th = thresholds[b]
    s = np.arange(N) / (N - 1)
    ax = axes[0, j]
    if b == "clamped":
        fil_c = eqx.tree_at(lambda f: f.stresslet, fils[b], jnp.asarray(th.stresslet))
        jac = np.asarray(stationary_jacobian(fil_c))
        yy = jac[1::3, 1::3][1:, 1:]  # bending block, bead 1 held by the clamp
        ev, vec = np.linalg.eig(yy)
        k = np.argmin(np.abs(ev - th.eigenvalue))
        assert abs(ev[k] - th.eigenvalue) < 1e-8 * abs(th.eigenvalue), (ev[k], th.eigenvalue)
        u = np.concatenate([[0.0], vec[:, k]])
        u = u / np.abs(u).max()
        for phase in np.linspace(0.0, np.pi, 6, endpoint=False):
            snap = np.real(u * np.exp(1j * phase))
            ax.plot(s, snap, color=plt.cm.plasma(phase / np.pi), lw=1.2)
        ax.plot(s, np.abs(u), "k--", lw=1, label="envelope |u|")
        ax.legend(fontsize=7)
        ax.set_title(f"clamped: half a period, $\\omega_c$ = {abs(th.eigenvalue.imag):.3g}")
    else:
        ax.plot(s, th.mode, "o-", ms=3)
        ax.set_title(f"{b}: {th.symmetry if b == 'free' else 'pinned at bead 1'}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("arc length s / L")
axes[0, 0].set_ylabel("transverse displacement")
fig.tight_layout()
fig.savefig(os.path.join(OUT, "02_unstable_modes.png"), dpi=110)

# %% [markdown]
# ## 4. Sensitivity of the threshold
#
# The threshold solves $g(s_0, \theta) = 0$, with $g$ the largest growth rate and $\theta$ the
# parameters. By the implicit function theorem $ds_{0,c}/d\theta = -g_\theta / g_{s_0}$, and
# `stability_threshold` gets $g_\theta$ and $g_{s_0}$ by automatic differentiation *through*
# the Newton solve of the stationary state and through the eigenvalue: one gradient, no
# extra threshold solves. We check $d\mathcal{A}_c/d\bar\kappa$ and $d\mathcal{A}_c/db_0$
# against central differences of two threshold solves at $\theta \pm h\theta$.

# %%
PARAMS = {"kbar": "bending_rigidity", "b0": "bond_length"}
STEPS = (1e-4,) if TEST_MODE else (1e-2, 1e-3, 1e-4)


def threshold_at(fil, field, value, a_c):
    """A_c of `fil` with one parameter replaced, searched near the old threshold."""
    new = eqx.tree_at(lambda f: getattr(f, field), fil, jnp.asarray(value, jnp.float64))
    th = jaxfil.stability_threshold(new, (0.8 * a_c, 1.2 * a_c), n_scan=N_SCAN, rtol=RTOL)
    return th.activity_number


fd_errors = {}
for b in BOUNDARIES:
    th = thresholds[b]
    for name, field in PARAMS.items():
        p = float(getattr(fils[b], field))
        ift = float(th.derivatives[f"dA_c/d{name}"])
        fds = []
        for h in STEPS:
            up = threshold_at(fils[b], field, p * (1 + h), th.activity_number)
            down = threshold_at(fils[b], field, p * (1 - h), th.activity_number)
            fds.append((up - down) / (2 * h * p))
        errs = [abs(fd - ift) / abs(ift) for fd in fds]
        fd_errors[(b, name)] = errs
        best = int(np.argmin(errs))  # truncation error ~h^2 against solve error ~rtol / h
        print(
            f"{b:9s} dA_c/d{name:4s} = {ift:+.8e} (implicit)  {fds[best]:+.8e} (central FD, "
            f"h = {STEPS[best]:g})  relative difference {errs[best]:.1e}"
        )
        assert errs[best] < 1e-5, (b, name, errs)

# %% [markdown]
# A physicist's sanity check needs no derivatives: the active velocities are a slip, independent
# of the viscosity $\eta$, while every passive (elastic) velocity is $\propto 1/\eta$. Doubling
# $\eta$ is therefore the same as halving $s_0$ and slowing time by 2, so $\mathcal{A}_c \propto
# 1/\eta$ *exactly*, at fixed $\bar\kappa$ and $b_0$.

# %%
for b in BOUNDARIES:
    a_c = thresholds[b].activity_number
    eta = float(fils[b].viscosity)
    doubled = threshold_at(fils[b], "viscosity", 2 * eta, 0.5 * a_c)
    print(f"{b:9s} A_c(2 eta) / A_c(eta) = {doubled / a_c:.10f}")
    assert abs(doubled / a_c - 0.5) < 1e-7, (b, doubled / a_c)

# %%
fig, ax = plt.subplots(figsize=(5.2, 3.8))
for (b, name), errs in fd_errors.items():
    ax.loglog(STEPS, errs, "o-", label=f"{b}, $\\bar\\kappa$" if name == "kbar" else f"{b}, $b_0$")
ax.loglog(STEPS, [h**2 for h in STEPS], "k:", label="$h^2$")
ax.set_xlabel("relative step h")
ax.set_ylabel("|FD - implicit| / |implicit|")
ax.set_title(r"$d\mathcal{A}_c/d\theta$: central differences vs implicit function theorem")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "02_threshold_sensitivity.png"), dpi=110)

# %% [markdown]
# ## 5. No hydrodynamics, no instability
#
# With `hydrodynamics="local"` every bead feels only its own drag. A stresslet then moves nothing
# (the dashed curves above are flat), the straight rest shape is the stationary state at every
# activity, and the spectrum is that of a passive elastic filament: all growth rates negative.
# The same automatic search finds no threshold.

# %%
for b in BOUNDARIES:
    w = np.asarray(scans_local[b].eigenvalues)
    spread = np.max(np.abs(w - w[0]))
    th = jaxfil.stability_threshold(local[b], (0.0, A_MAX), n_scan=N_SCAN)
    print(
        f"{b:9s} local drag: threshold {th.activity_number}, largest growth rate "
        f"{th.growth_rate:+.3e}, variation of the spectrum with A_s {spread:.1e}"
    )
    assert np.isnan(th.activity_number) and th.kind == "none", b
    assert th.growth_rate < 0.0, b
    assert spread < 1e-12 * np.max(np.abs(w)), b  # activity drops out entirely

print(f"notebook ran in {time.perf_counter() - T0:.0f} s")
