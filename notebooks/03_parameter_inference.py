# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Inferring activity and rigidity from a noisy beat, by gradients through the solver
#
# A tethered active filament (Laskar & Adhikari 2015) beats: its activity $s_0$ bends it, its
# bending rigidity $\bar\kappa$ straightens it, and above the threshold the two settle on a
# limit cycle. Given a noisy movie of the beat, what are $s_0$ and $\bar\kappa$, and how well are
# they known? Every `jaxfil.simulate` run is differentiable, so we can answer by least squares
# with exact gradients through the stiff implicit solve:
#
# 1. synthetic data: run to the beat, then observe one period with positional noise $\sigma$;
# 2. check the reverse-mode gradient of the loss against central finite differences;
# 3. fit $(\log s_0, \log\bar\kappa)$ with `jaxfil.fit` (L-BFGS) and report the Laplace
#    uncertainty $\sigma^2\mathbf{H}^{-1}$ against the truth;
# 4. look at the loss landscape around the optimum, with the Laplace ellipse on it;
# 5. (full mode) a coverage study: refit for several noise seeds, compare the scatter of the
#    estimates with the reported standard deviations;
# 6. data seen in an unknown, drifting frame (each frame its own rigid motion): fit a loss
#    built from `jaxfil.aligned_distance`, blind to rigid motions, and recover the same values.
#
# `JAXFIL_TEST_MODE=1` runs a tiny version (the test suite does; it is the suite's check of
# `jaxfil.fit` on a simulated run): an $N = 8$ filament relaxing and turning from a bent shape
# over $t = 3000$.

# %%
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
SIGMA = 0.05  # positional noise of the observation, in bead radii
CHI2_99 = 9.21  # 99 % quantile of chi-square with 2 degrees of freedom

if TEST_MODE:
    N, S0, KBAR = 8, 1.0, 0.4
    TEMPLATE = jaxfil.ActiveFilament(n_beads=N, boundary="tethered")
    RTOL, ATOL = 1e-6, 1e-8
    N_OBS = 10  # observed frames after the initial one
    GRID = 5  # loss landscape points per axis
else:
    N, A_S, KBAR = 16, 400.0, 0.4
    TEMPLATE = jaxfil.ActiveFilament.from_activity_number(A_S, n_beads=N, boundary="tethered")
    S0 = float(TEMPLATE.stresslet)
    # ~1800 implicit steps per period; each solve and gradient costs seconds, hence the
    # modest grid and number of refits
    RTOL, ATOL = 1e-5, 1e-7
    N_OBS = 24
    GRID = 5
    N_SEEDS = 3  # coverage study
TRUTH = np.array([np.log(S0), np.log(KBAR)])  # the fitted parameters: theta = log(s0, kbar)
print(f"N = {N}, s0 = {S0:.6g}, kbar = {KBAR}, A_s = {float(TEMPLATE.activity_number):.1f}")


def filament(theta):
    """The model at theta = (log s0, log kbar); every other parameter is the template's."""
    return jaxfil.with_parameters(
        TEMPLATE, stresslet=jnp.exp(theta[0]), bending_rigidity=jnp.exp(theta[1])
    )


# %% [markdown]
# ## 1. Synthetic data
#
# In full mode the filament starts from a slightly perturbed straight shape and buckles; after
# the transient it beats periodically. We measure the period from the end bead's upward
# crossings of its mean $x$, take the last frame of the transient (on the limit cycle) as the
# start of the observation, and record one period in `N_OBS` frames with Gaussian noise
# $\sigma$ on every coordinate. In test mode the "observation" is a relaxing bent filament.
#
# **The initial condition.** The model has to start somewhere. Starting it from the *noisy*
# first observed frame biases the estimate: in test mode (a far-from-equilibrium bent start)
# that put the truth 7 Laplace standard deviations away, since the start's noise propagates
# into every later frame and is not in the error model. The principled fix is to fit the $3N$
# starting positions too ($6N$ more gradients for the finite-difference Hessian); here we take
# the simpler view that the initial shape is known (e.g. imaged long before the movie, or
# averaged over many exposures) and start the model from the clean frame 0, which is then not
# a residual.

# %%
if TEST_MODE:
    start = jaxfil.straight(N, perturbation=1.0, seed=3)
    T_OBS = 3000.0
else:
    T_TRANSIENT = 3.2e5
    transient = jaxfil.simulate(
        filament(TRUTH),
        jaxfil.straight(N, perturbation=0.05, seed=0),
        T_TRANSIENT,
        n_saves=641,
        rtol=RTOL,
        atol=ATOL,
    )
    x_end = np.asarray(transient.positions[:, -1, 0])
    t_tr = np.asarray(transient.t)
    late = t_tr > 1e5  # on the limit cycle (the beat sets in by t ~ 6e4)
    mean = x_end[late].mean()
    i_up = np.where(late[:-1] & (x_end[:-1] < mean) & (x_end[1:] >= mean))[0]
    crossings = t_tr[i_up] + (mean - x_end[i_up]) / (x_end[i_up + 1] - x_end[i_up]) * (
        t_tr[1] - t_tr[0]
    )
    periods = np.diff(crossings)
    T_OBS = float(periods.mean())
    print(f"beat periods after the transient: {np.round(periods)} (mean {T_OBS:.4g})")
    assert len(periods) >= 2 and periods.std() < 0.02 * T_OBS  # a periodic beat
    assert 4e4 < T_OBS < 8e4
    start = transient.positions[-1]
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(t_tr, x_end, lw=1)
    ax.axhline(mean, color="0.5", lw=0.6)
    ax.set_xlabel("t")
    ax.set_ylabel("end bead x")
    ax.set_title(f"transient to the beat, period {T_OBS:.4g}")
    fig.tight_layout()
    fig.savefig(os.path.join(OUT, "03_transient.png"), dpi=100)


# %% [markdown]
# ### One compiled solve for everything
#
# Compiling a differentiated stiff solve takes ~30 s, far more than running it, and
# `jaxfil.fit` compiles the value-and-gradient of whatever objective it is given (once per
# call). So the solve is compiled exactly once, as one function of $(\theta, \mathbf{R}_0)$
# returning the observed frames *and* their Jacobian $\partial\mathbf{R}_t/\partial\theta$ by
# forward mode (`diffrax.ForwardMode`: with 2 parameters against thousands of outputs, two
# tangents are cheaper than one reverse pass). Every loss reaches it through a
# `jax.custom_vjp` whose rules are `jax.pure_callback`s into that executable: the backward
# rule is $\mathbf{J}^T\bar{\mathbf{r}}$, so gradients stay exact. The objectives `jaxfil.fit`
# then compiles are tiny, and the fits, the gradient check, the landscape and the refits of
# the coverage study all reuse the one compiled solve.


# %%
def trajectory_of(theta, positions0):
    traj = jaxfil.simulate(
        filament(theta),
        positions0,
        T_OBS,
        n_saves=N_OBS + 1,
        rtol=RTOL,
        atol=ATOL,
        adjoint=diffrax.ForwardMode(),
    )
    return traj.positions[1:]


@jax.jit
def trajectory_and_jacobian(theta, positions0):
    """Frames 1..N_OBS (N_OBS, N, 3) and their Jacobian in theta (N_OBS, N, 3, 2)."""

    def along(tangent):
        return jax.jvp(lambda th: trajectory_of(th, positions0), (theta,), (tangent,))

    frames, jac = jax.vmap(along, out_axes=(None, -1))(jnp.eye(2))
    return frames, jac


OUT_SHAPE = jax.ShapeDtypeStruct((N_OBS, N, 3), jnp.float64)
JAC_SHAPE = jax.ShapeDtypeStruct((N_OBS, N, 3, 2), jnp.float64)


def _callback(theta, positions0):
    return jax.pure_callback(
        trajectory_and_jacobian,
        (OUT_SHAPE, JAC_SHAPE),
        theta,
        positions0,
        vmap_method="sequential",
    )


@jax.custom_vjp
def trajectory(theta, positions0):
    """Observed frames 1..N_OBS of the model at theta, from positions0 (no recompilation)."""
    return _callback(theta, positions0)[0]


def _trajectory_fwd(theta, positions0):
    frames, jac = _callback(theta, positions0)
    return frames, (jac, positions0)


def _trajectory_bwd(saved, cotangent):
    jac, positions0 = saved
    return jnp.tensordot(cotangent, jac, axes=3), jnp.zeros_like(positions0)


trajectory.defvjp(_trajectory_fwd, _trajectory_bwd)

# Direct calls go through the callback too: JAX runs callbacks with the CPU as default device,
# which is part of the tracing context, so a direct call of `trajectory_and_jacobian` would
# compile a second executable instead of warming the one every loss uses.
solve_and_jacobian = jax.jit(_callback)
t = time.perf_counter()
frames, _ = solve_and_jacobian(TRUTH, start)
clean = jnp.concatenate([start[None], frames])  # (N_OBS + 1, N, 3)
print(f"solve with forward-mode Jacobian compiled and run in {time.perf_counter() - t:.1f} s")
t = time.perf_counter()
solve_and_jacobian(TRUTH, start)[1].block_until_ready()
print(f"one solve with its Jacobian: {time.perf_counter() - t:.2f} s")


def observe(seed):
    """One noisy observation of the clean run: (N_OBS + 1, N, 3)."""
    return np.asarray(clean) + SIGMA * np.random.default_rng(seed).standard_normal(clean.shape)


data = observe(0)


# %%
def plot_frames(ax, frames, style, label, **kw):
    for k, r in enumerate(frames):
        ax.plot(r[:, 0], r[:, 1], style, label=label if k == 0 else None, **kw)


fig, ax = plt.subplots(figsize=(6, 5))
plot_frames(ax, np.asarray(clean), "-", "clean", color="0.6", lw=0.8)
plot_frames(ax, data, ".", f"observed, $\\sigma$ = {SIGMA}", color="C0", ms=3)
ax.plot(*np.asarray(start)[0, :2], "k^", ms=8, label="tether")
ax.set_aspect("equal")
ax.set_xlabel("x")
ax.set_ylabel("y")
ax.set_title(f"synthetic data: {N_OBS + 1} frames over t = {T_OBS:.4g}")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "03_data.png"), dpi=100)

# %% [markdown]
# ## 2. The gradient, checked
#
# The objective is $\mathcal{L}(\theta) = \frac12\sum (\mathbf{R}^\mathrm{model}_t -
# \mathbf{R}^\mathrm{obs}_t)^2$ over frames $1..N_\mathrm{obs}$. Its exact gradient at a
# point away from the optimum is compared with central differences of the loss
# ($h = 10^{-6}$ in $\log$-parameters); the adaptive step sequence is the same for both
# perturbed solves at this $h$, so the two agree to the finite-difference truncation error.


# %%
def residuals_from(theta, obs):
    return trajectory(theta, start) - obs[1:]


def plain_loss(theta, obs):
    return 0.5 * jnp.sum(residuals_from(theta, obs) ** 2)


loss_and_grad = jax.jit(jax.value_and_grad(plain_loss))
loss_only = jax.jit(plain_loss)
theta_check = TRUTH + np.array([0.1, -0.15])
value, grad = loss_and_grad(theta_check, data)
H = 1e-6
fd = np.array(
    [
        (loss_only(theta_check + H * e, data) - loss_only(theta_check - H * e, data)) / (2 * H)
        for e in np.eye(2)
    ]
)
rel = np.abs(np.asarray(grad) - fd) / np.abs(fd)
print(f"loss {float(value):.6e}")
for name, g, f, r in zip(("log s0", "log kbar"), np.asarray(grad), fd, rel, strict=True):
    print(f"dL/d{name:8s} exact (AD) {g:+.10e}  central FD {f:+.10e}  relative {r:.1e}")
assert np.all(rel < 1e-5), rel

# %% [markdown]
# ## 3. The fit
#
# `jaxfil.fit` runs L-BFGS on $\mathcal{L}$ from a start 20 % off in $s_0$ and 25 % off in
# $\bar\kappa$ (log-parameters keep both positive), then takes the Hessian $\mathbf{H}$ by
# central differences of the exact gradient and returns the Laplace covariance
# $\hat\sigma^2\mathbf{H}^{-1}$, with $\hat\sigma^2 = 2\mathcal{L}/(n - 2)$ estimated from the
# $n$ residuals. The truth must lie inside the 99 % ellipse,
# $\chi^2 = \Delta^T\mathbf{C}^{-1}\Delta < 9.21$.

# %%
THETA0 = TRUTH + np.array([np.log(0.8), np.log(1.25)])


def as_vector(p):
    return jnp.stack([p["log_s0"], p["log_kbar"]])


def fit_plain(obs, theta0=THETA0):
    return jaxfil.fit(
        lambda p: residuals_from(as_vector(p), obs),
        {"log_s0": theta0[0], "log_kbar": theta0[1]},
    )


def chi2_of(res, theta_true=TRUTH):
    """Delta^T C^-1 Delta; ravel_pytree orders the keys: (log_kbar, log_s0)."""
    est = np.array([res.params["log_s0"], res.params["log_kbar"]])
    delta = (est - theta_true)[::-1]
    return float(delta @ np.linalg.solve(res.covariance, delta)), est


t = time.perf_counter()
res = fit_plain(data)
t_fit = time.perf_counter() - t
chi2, est = chi2_of(res)
std = np.array([res.std["log_s0"], res.std["log_kbar"]])
print(f"fit: {res.n_steps} L-BFGS steps in {t_fit:.1f} s, converged {res.converged}, ")
print(f"|grad| = {res.gradient_norm:.1e}, noise estimate {res.noise_std:.4f} (true {SIGMA})")
print(res.summary({"log_kbar": TRUTH[1], "log_s0": TRUTH[0]}))
print()
print("| parameter | true | estimate | Laplace std | (estimate - true) / std |")
print("|---|---|---|---|---|")
for name, tv, ev, sd in zip(
    ("s0", "kbar"), np.exp(TRUTH), np.exp(est), std * np.exp(est), strict=True
):
    print(f"| {name} | {tv:.6g} | {ev:.6g} | {sd:.2g} | {(ev - tv) / sd:+.2f} |")
rho = res.covariance[0, 1] / np.sqrt(res.covariance[0, 0] * res.covariance[1, 1])
print(
    f"\nchi2 = {chi2:.2f} (99 % ellipse: < {CHI2_99}); correlation(log s0, log kbar) = {rho:+.3f}"
)
assert res.converged and res.gradient_norm < 1e-3 * float(np.max(np.abs(grad)))
assert abs(res.noise_std - SIGMA) < 0.15 * SIGMA  # the residuals are the noise
assert chi2 < CHI2_99, chi2
assert np.all(std < 0.02 if TEST_MODE else np.inf), std  # an informative ellipse: to 2 %
assert "true" in res.summary({"log_kbar": TRUTH[1], "log_s0": TRUTH[0]})

# %%
fig, ax = plt.subplots(figsize=(5, 3.5))
hist = res.history
ax.semilogy(np.arange(len(hist)), hist, "o-", ms=4, label=r"$\mathcal{L}$")
n_res = N_OBS * N * 3
ax.axhline(0.5 * (n_res - 2) * SIGMA**2, color="k", ls=":", lw=1, label=r"$(n-2)\sigma^2/2$")
ax.set_xlabel("L-BFGS step")
ax.set_ylabel("loss")
ax.set_title("convergence")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "03_convergence.png"), dpi=100)

# %% [markdown]
# ## 4. The loss landscape and the Laplace ellipse
#
# The loss on a grid of $\pm 4$ Laplace standard deviations around the optimum, one `jax.vmap`
# of the jit-able loss over the grid (the callback evaluates the points one after the other
# with the compiled solve). We plot $2(\mathcal{L} - \mathcal{L}^*)/\hat\sigma^2$, which the
# Laplace approximation says is $\Delta^T\mathbf{C}^{-1}\Delta$, a $\chi^2_2$: its 9.21 level
# set should be the 99 % ellipse.

# %%
offsets = np.linspace(-4.0, 4.0, GRID)
g0, g1 = np.meshgrid(est[0] + offsets * std[0], est[1] + offsets * std[1], indexing="xy")
grid = jnp.asarray(np.stack([g0.ravel(), g1.ravel()], axis=1))
t = time.perf_counter()
landscape = np.asarray(jax.jit(jax.vmap(plain_loss, in_axes=(0, None)))(grid, data))
print(f"{grid.shape[0]} loss evaluations in {time.perf_counter() - t:.1f} s")
dchi2 = (2.0 * (landscape - res.loss) / res.noise_std**2).reshape(g0.shape)
# the quadratic model of the Laplace approximation at every grid point
cov = res.covariance[::-1, ::-1]  # (log s0, log kbar) order
d = np.stack([g0 - est[0], g1 - est[1]], axis=-1)
quadratic = np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d)
assert np.all(dchi2 > -1e-6 * np.max(dchi2)), "the fit is the minimum of the grid"
inner = quadratic < 2 * CHI2_99  # near the optimum the loss is the Laplace quadratic
rel_quad = np.max(np.abs(dchi2[inner] - quadratic[inner]) / np.maximum(quadratic[inner], 1.0))
print(
    f"loss vs Laplace quadratic within the 2 x 99 % region: max relative difference {rel_quad:.2f}"
)
assert rel_quad < 0.2

fig, ax = plt.subplots(figsize=(5.5, 4.5))
cs = ax.contourf(g0, g1, dchi2, levels=20, cmap="viridis")
fig.colorbar(cs, ax=ax, label=r"$2(\mathcal{L}-\mathcal{L}^*)/\hat\sigma^2$")
ax.contour(g0, g1, dchi2, levels=[CHI2_99], colors="w", linestyles="--", linewidths=1)
phi = np.linspace(0, 2 * np.pi, 200)
ellipse = est[:, None] + np.linalg.cholesky(cov) @ (
    np.sqrt(CHI2_99) * np.stack([np.cos(phi), np.sin(phi)])
)
ax.plot(*ellipse, "r-", lw=1.5, label="Laplace 99 % ellipse")
ax.plot(*est, "r+", ms=10, label="estimate")
ax.plot(*TRUTH, "w*", ms=10, label="truth")
ax.set_xlabel(r"$\log s_0$")
ax.set_ylabel(r"$\log\bar\kappa$")
ax.set_title("loss landscape (dashed: level 9.21)")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "03_landscape.png"), dpi=100)

# %% [markdown]
# ## 5. Coverage (full mode)
#
# If the Laplace standard deviations are honest, refits of independent noisy observations
# scatter by about that much around the truth, and their $\chi^2$ values average 2.

# %%
if not TEST_MODE:
    estimates, stds, chi2s = [], [], []
    for seed in range(1, N_SEEDS + 1):
        r = fit_plain(observe(seed), theta0=est)
        c, e = chi2_of(r)
        estimates.append(e)
        stds.append([r.std["log_s0"], r.std["log_kbar"]])
        chi2s.append(c)
        print(f"seed {seed}: log s0 {e[0]:+.5f}, log kbar {e[1]:+.5f}, chi2 {c:.2f}")
    estimates, stds = np.array(estimates), np.array(stds)
    print("\n| parameter | scatter of estimates (std over seeds) | mean Laplace std | ratio |")
    print("|---|---|---|---|")
    for j, name in enumerate(("log s0", "log kbar")):
        spread = estimates[:, j].std(ddof=1)
        print(
            f"| {name} | {spread:.3g} | {stds[:, j].mean():.3g} | "
            f"{spread / stds[:, j].mean():.2f} |"
        )
    print(f"mean chi2 over {N_SEEDS} seeds: {np.mean(chi2s):.2f} (expected 2)")
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(*ellipse, "r-", lw=1, label="Laplace 99 % ellipse (seed 0)")
    ax.plot(estimates[:, 0], estimates[:, 1], "o", label="refits, other seeds")
    ax.plot(*TRUTH, "k*", ms=10, label="truth")
    ax.set_xlabel(r"$\log s_0$")
    ax.set_ylabel(r"$\log\bar\kappa$")
    ax.legend(fontsize=7)
    ax.set_title("coverage")
    fig.tight_layout()
    fig.savefig(os.path.join(OUT, "03_coverage.png"), dpi=100)

# %% [markdown]
# ## 6. Data in an unknown, drifting frame
#
# Now suppose the camera frame is unknown and, worse, every frame comes with its own unknown
# rotation and translation (a drifting, turning stage). The positions are useless as they stand,
# but the *shapes* are not. A tethered filament in an unbounded fluid is equivariant under
# rigid motions, so the model may start from the first observed frame in whatever pose it came;
# it then differs from every later observed frame by some rigid motion, which
# `jaxfil.aligned_distance` (Kabsch superposition, exact gradient by the envelope theorem)
# removes. The residual of frame $t$ is $\sqrt{N\,d_t}$, $d_t$ the aligned mean squared
# distance, so that $\mathcal{L}$ is again half the sum of squared (aligned) coordinate
# residuals; the noise level is estimated with $3N - 6$ degrees of freedom per frame (a rigid
# motion fitted away per frame), and the covariance rescaled with it.


# %%
def random_rotation(g):
    q, r = np.linalg.qr(g.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q * np.sign(np.linalg.det(q))


frame_rng = np.random.default_rng(42)
drifting = np.stack(
    [r @ random_rotation(frame_rng).T + 50.0 * frame_rng.standard_normal(3) for r in data]
)


def aligned_residuals(theta, obs):
    model = trajectory(theta, start)  # in the lab pose: any pose will do
    return jnp.sqrt(N * jaxfil.aligned_distance(model, obs[1:]))


print(
    "loss at the truth: plain positions "
    f"{float(plain_loss(TRUTH, drifting)):.3e}, aligned shapes "
    f"{float(0.5 * jnp.sum(aligned_residuals(TRUTH, drifting) ** 2)):.3e}"
)
t = time.perf_counter()
res_inv = jaxfil.fit(
    lambda p: aligned_residuals(as_vector(p), drifting),
    {"log_s0": THETA0[0], "log_kbar": THETA0[1]},
    noise_std=1.0,  # rescaled below
)
sigma_inv = np.sqrt(2.0 * res_inv.loss / (N_OBS * (3 * N - 6) - 2))
cov_inv = sigma_inv**2 * res_inv.covariance
est_inv = np.array([res_inv.params["log_s0"], res_inv.params["log_kbar"]])
std_inv = np.sqrt(np.diag(cov_inv))[::-1]
delta = (est_inv - TRUTH)[::-1]
chi2_inv = float(delta @ np.linalg.solve(cov_inv, delta))
print(
    f"aligned fit: {res_inv.n_steps} steps in {time.perf_counter() - t:.1f} s, "
    f"noise {sigma_inv:.4f}"
)
print("| parameter | true | positions fit | aligned-shape fit (drifting frame) |")
print("|---|---|---|---|")
for j, name in enumerate(("log s0", "log kbar")):
    print(
        f"| {name} | {TRUTH[j]:+.5f} | {est[j]:+.5f} +/- {std[j]:.2g} | "
        f"{est_inv[j]:+.5f} +/- {std_inv[j]:.2g} |"
    )
print(f"chi2 of the truth under the aligned fit: {chi2_inv:.2f}")
assert res_inv.converged and chi2_inv < CHI2_99, chi2_inv
assert abs(sigma_inv - SIGMA) < 0.2 * SIGMA
# the same parameters as the fit in the lab frame, within the (larger) aligned uncertainty
assert np.all(np.abs(est_inv - est) < 3 * std_inv), (est_inv, est, std_inv)

# %%
fig, axes = plt.subplots(1, 2, figsize=(9, 4))
plot_frames(axes[0], drifting, ".-", "observed (drifting frame)", ms=2, lw=0.5)
axes[0].set_title("what the drifting camera sees")
axes[0].set_aspect("equal")
fitted = np.asarray(solve_and_jacobian(jnp.asarray(est_inv), start)[0])
psi_obs = np.stack([np.linalg.norm(np.diff(np.diff(f, axis=0), axis=0), axis=1) for f in drifting])
psi_fit = np.stack([np.linalg.norm(np.diff(np.diff(f, axis=0), axis=0), axis=1) for f in fitted])
axes[1].plot(psi_obs[1:].T, ".", color="C0", ms=3)
axes[1].plot(psi_fit.T, "-", color="C3", lw=0.8)
axes[1].set_xlabel("bead")
axes[1].set_ylabel(r"$|\mathbf{R}_{n+1} - 2\mathbf{R}_n + \mathbf{R}_{n-1}|$ (frame-free)")
axes[1].set_title("curvature along the filament: data (dots), aligned fit (lines)")
fig.tight_layout()
fig.savefig(os.path.join(OUT, "03_drifting_frame.png"), dpi=100)

print(f"notebook ran in {time.perf_counter() - T0:.0f} s")
