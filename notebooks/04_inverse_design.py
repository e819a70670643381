# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Inverse design of an activity profile, by gradients through the solver
#
# A tethered active filament (Laskar & Adhikari 2015) carries an extensile stresslet $s_0$ on
# every bead. Here the activity is not uniform: it is a smooth profile $s_0(n)$ along the
# chain, and we ask the inverse question: *which profile makes the filament move the way we
# want?* Every `jaxfil.simulate` run is differentiable in the profile, so the design is a
# least-squares problem with exact gradients through the stiff implicit solve.
#
# **The design space.** With $x_n \in [-1, 1]$ the position of bead $n$ along the chain
# (pivot at $-1$, free end at $+1$) and $P_k$ the Legendre polynomials,
#
# $$s_0(n) = \bar s\, \exp\Big(\theta_0 + \sum_{k=1}^{K}\theta_k P_k(x_n)\Big),$$
#
# with $\bar s$ the uniform reference activity. The exponential keeps every bead extensile
# ($s_0 > 0$) whatever the optimiser does: a contractile segment would be a different physical
# system (no buckling instability drives it), and a profile that changes sign also admits
# degenerate designs in which opposite stresslets cancel. $\theta_0$ scales the overall
# activity, $\theta_1$ tilts it towards the free end, $\theta_2$ moves it between the middle
# and the ends. A small ridge penalty $\frac{\lambda}{2}\sum_{k\ge1}\theta_k^2$ picks the
# least-shaped profile among those that meet the targets (there are more parameters than
# targets).
#
# - **Full mode** (N = 12, $\mathcal{A}_s = 400$): the filament settles into rigid rotation
#   about its pivot (a planar bent shape sweeping round in its own plane). We design the
#   profile so that the rotation is 30 % faster with the tip 1.5 bead radii closer to the
#   axis, the observables measured over a window on the attractor: the rotation rate from the
#   unwrapped tip angle and the tip's distance from the rotation axis. A fresh run of the
#   designed filament checks that it reaches the designed state. Optionally (section 6, off by
#   default for its cost), the derivative of the period of the rotating state with respect to
#   the activity of every bead, by `jax.grad` through `jaxfil.limit_cycle` (implicit function
#   theorem), compared with the estimate from the windowed simulation.
# - **Test mode** (`JAXFIL_TEST_MODE=1`, N = 8, run by the test suite): a bent filament relaxing
#   and turning about its pivot over $t = 2000$; we design the profile so that the tip ends at
#   a chosen point, a few Adam steps, and check the gradient against central differences.
#
# As in notebook 03, the differentiated solve is compiled exactly once: one function returning
# the observables *and* their Jacobian in $\theta$ by forward mode (three tangents are cheaper
# than a reverse pass here), behind a `jax.custom_vjp`, so that every loss, gradient check and
# fit reuses the compiled executable.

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
import optax
from numpy.polynomial import legendre

import jaxfil

TEST_MODE = bool(os.environ.get("JAXFIL_TEST_MODE"))
OUT = os.environ.get("JAXFIL_NOTEBOOK_OUTPUT", ".")
T0 = time.perf_counter()
K = 2  # Legendre modes beyond the mean: theta = (theta_0, theta_1, theta_2)
RTOL, ATOL = 1e-6, 1e-8

if TEST_MODE:
    N, A_S = 8, 300.0
    MAX_STEPS = 5_000  # a runaway solve fails fast instead of grinding on
else:
    N, A_S = 12, 400.0
    T_SETTLE = 3e5
    N_WINDOW = 40  # saved frames per period in the window
    MAX_STEPS = 20_000  # ~2800 steps over the two periods of a design run
    # Section 6 (the limit cycle) is off by default: see there
    LIMIT_CYCLE = bool(os.environ.get("JAXFIL_NOTEBOOK_LIMIT_CYCLE"))
TEMPLATE = jaxfil.ActiveFilament.from_activity_number(A_S, n_beads=N, boundary="tethered")
S_REF = float(TEMPLATE.stresslet)
BASIS = np.asarray(legendre.legvander(np.linspace(-1.0, 1.0, N), K)[:, 1:])  # (N, K)
print(f"N = {N}, A_s = {A_S}, uniform s0 = {S_REF:.6g}")


def profile(theta):
    """The activity profile s0(n), (N,): positive for every theta."""
    return S_REF * jnp.exp(theta[0] + jnp.asarray(BASIS) @ theta[1:])


def filament(theta):
    return jaxfil.with_parameters(TEMPLATE, stresslet=profile(theta))


# %% [markdown]
# ## 1. The motion to design, and its observables
#
# **Test mode.** The filament starts as an arc (radius 40, slightly out of plane), relaxes and
# turns about the pivot; the observable is the tip's position relative to the pivot, in the
# plane, at $t = 2000$.
#
# **Full mode.** From a perturbed straight shape the uniform filament settles into the
# rotating state (`jaxfil.classify_run`). Its last frame $\mathbf{R}^*$ starts every design
# run: each solve runs one period $T^*$ to relax onto the attractor of the new profile, then
# one more period, the window, saved at `N_WINDOW` frames. About the baseline rotation axis
# $\hat{\boldsymbol\Omega}^*$ through the pivot, the tip's angle is unwrapped from the signed
# angles between consecutive frames ($\operatorname{atan2}$ of cross and dot products, smooth
# in the positions); its least-squares slope in time is the rotation rate $\Omega$, and the
# mean distance of the tip from the axis is the tip radius $\rho$.

# %%
if TEST_MODE:
    bent = jaxfil.arc(N, 4.0, radius=40.0)
    START = bent.at[:, 2].add(0.3 * jnp.sin(jnp.arange(N)))
    T_RUN, N_SAVES = 2000.0, 21
else:

    def settle_from_straight(fil):
        """A run of `fil` from a perturbed straight shape to T_SETTLE, and its classification."""
        run = jaxfil.simulate(
            fil,
            jaxfil.straight(N, perturbation=0.05, seed=0),
            T_SETTLE,
            n_saves=301,
            rtol=RTOL,
            atol=ATOL,
        )
        return run, jaxfil.classify_run(fil, run.t, run.positions)

    settle, baseline_state = settle_from_straight(TEMPLATE)
    print(f"uniform profile after t = {T_SETTLE:g}: {baseline_state.summary()}")
    assert baseline_state.state == "rotating", baseline_state.summary()
    START = settle.positions[-1]
    omega_vec = np.asarray(jaxfil.angular_velocity(TEMPLATE, START))
    AXIS = omega_vec / np.linalg.norm(omega_vec)
    PERIOD = 2 * np.pi / np.linalg.norm(omega_vec)
    E1 = np.cross(AXIS, [1.0, 0.0, 0.0])
    E1 /= np.linalg.norm(E1)
    E2 = np.cross(AXIS, E1)
    T_RUN, N_SAVES = 2 * PERIOD, 2 * N_WINDOW + 1
    print(f"rotation axis {np.round(AXIS, 4)}, period from Omega: {PERIOD:.6g}")


def rotation_observables(t, positions):
    """(Omega, rho) over the frames: rate of the unwrapped tip angle about AXIS, tip radius."""
    tip = positions[:, -1] - positions[:, 0]
    u = jnp.stack([tip @ E1, tip @ E2], axis=-1)
    cross = u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0]
    dphi = jnp.arctan2(cross, jnp.sum(u[:-1] * u[1:], axis=-1))
    phi = jnp.concatenate([jnp.zeros(1), jnp.cumsum(dphi)])
    tc = t - jnp.mean(t)
    omega = jnp.sum(tc * (phi - jnp.mean(phi))) / jnp.sum(tc**2)
    rho = jnp.mean(jnp.linalg.norm(u, axis=-1))
    return jnp.stack([omega, rho])


def observables(theta):
    """The designed observables, (2,), and the saved frames (N_SAVES, N, 3)."""
    traj = jaxfil.simulate(
        filament(theta),
        START,
        T_RUN,
        n_saves=N_SAVES,
        rtol=RTOL,
        atol=ATOL,
        max_steps=MAX_STEPS,
        adjoint=diffrax.ForwardMode(),
    )
    if TEST_MODE:
        obs = traj.positions[-1, -1, :2] - traj.positions[-1, 0, :2]
    else:
        obs = rotation_observables(traj.t[N_WINDOW:], traj.positions[N_WINDOW:])
    return obs, traj.positions


N_PARAMS = K + 1


@jax.jit
def observables_and_jacobian(theta):
    """Observables (2,), their Jacobian in theta (2, K + 1), and the frames."""

    def along(tangent):
        return jax.jvp(observables, (theta,), (tangent,), has_aux=True)

    obs, jac, frames = jax.vmap(along, out_axes=(None, -1, None))(jnp.eye(N_PARAMS))
    return obs, jac, frames


SHAPES = (
    jax.ShapeDtypeStruct((2,), jnp.float64),
    jax.ShapeDtypeStruct((2, N_PARAMS), jnp.float64),
    jax.ShapeDtypeStruct((N_SAVES, N, 3), jnp.float64),
)


def _evaluate_or_nan(theta):
    # A design step into a region where the solve fails (the filament collapses, the step
    # budget runs out) gives NaN, which the optimiser's line search treats as "step too long".
    try:
        return observables_and_jacobian(theta)
    except RuntimeError as error:
        print(f"solve failed at theta = {np.asarray(theta)}: {str(error).splitlines()[0]}")
        return tuple(np.full(s.shape, np.nan) for s in SHAPES)


def _callback(theta):
    return jax.pure_callback(_evaluate_or_nan, SHAPES, theta, vmap_method="sequential")


# Every evaluation goes through the callback, the first one included: a jitted function called
# from inside a callback does not reuse the executable compiled for a call from outside it
# (JAX 0.10), which would compile the solve twice.
evaluate = jax.jit(_callback)


@jax.custom_vjp
def observe(theta):
    """The observables at theta, through the one compiled solve (no recompilation)."""
    return _callback(theta)[0]


def _observe_fwd(theta):
    obs, jac, _ = _callback(theta)
    return obs, jac


def _observe_bwd(jac, cotangent):
    return (cotangent @ jac,)


observe.defvjp(_observe_fwd, _observe_bwd)

t = time.perf_counter()
theta_uniform = jnp.zeros(N_PARAMS)
obs0, jac0, frames0 = evaluate(theta_uniform)
print(f"solve with forward-mode Jacobian compiled and run in {time.perf_counter() - t:.1f} s")
t = time.perf_counter()
evaluate(theta_uniform)[1].block_until_ready()
print(f"one solve with its Jacobian: {time.perf_counter() - t:.2f} s")
print("uniform profile: observables", np.asarray(obs0))
print("d(observables)/d(theta):\n", np.asarray(jac0))

# the tethered bead never moves, and the springs hold the chain together (the extensile
# stresslets stretch the bonds somewhat beyond their rest length b0 = 4)
assert float(jnp.max(jnp.abs(frames0[:, 0] - START[0:1]))) < 1e-8
bond = np.asarray(jnp.linalg.norm(jnp.diff(frames0, axis=1), axis=-1))
print(f"bond lengths over the run: {bond.min():.3f} .. {bond.max():.3f}")
assert 3.5 < bond.min() and bond.max() < 5.0
if not TEST_MODE:
    # the window observables of the uniform profile are those of the settled rotation
    assert abs(float(obs0[0]) / np.linalg.norm(omega_vec) - 1) < 1e-3, float(obs0[0])

# %% [markdown]
# ## 2. Targets and the loss
#
# Residuals $r = (\text{observable} - \text{target})/\text{scale}$, followed by the ridge
# terms $\sqrt\lambda\,\theta_{k\ge1}$; the loss is $\frac12\sum r^2$.

# %%
if TEST_MODE:
    # end with the tip 31 radii from the pivot at 11 degrees, instead of the uniform
    # profile's 30.9 at 5.7 degrees: turn less
    TARGET = 31.0 * np.array([np.cos(np.radians(11.0)), np.sin(np.radians(11.0))])
    SCALE = np.array([1.0, 1.0])  # bead radii
    RIDGE = 1e-2
else:
    TARGET = np.array([1.3 * float(obs0[0]), float(obs0[1]) - 1.5])
    SCALE = np.array([0.01 * TARGET[0], 0.1])  # 1 % of the rate, 0.1 bead radius
    # strong enough that the Hessian jaxfil.fit takes at the end is safely positive definite
    # along the valley of exact designs (curvature 100 / 400^2 in its whitened coordinates)
    RIDGE = 100.0
print("targets:", TARGET, " scales:", SCALE)


def residuals(theta):
    return jnp.concatenate([(observe(theta) - TARGET) / SCALE, jnp.sqrt(RIDGE) * theta[1:]])


def loss(theta):
    return 0.5 * jnp.sum(residuals(theta) ** 2)


loss_and_grad = jax.jit(jax.value_and_grad(loss))

# %% [markdown]
# ## 3. The gradient, checked
#
# The exact directional derivative $\nabla\mathcal{L}\cdot\mathbf{v}$ along a random unit
# direction, against the central difference $(\mathcal{L}(\theta + h\mathbf{v}) -
# \mathcal{L}(\theta - h\mathbf{v}))/2h$ of two more solves ($h = 10^{-6}$). The AD derivative
# is that of the discretised solve with its step sizes held fixed (diffrax's PID controller
# stops gradients through the step-size choice), while the finite difference also sees the
# step sizes move with $\theta$; the two therefore agree to about the solver's error control,
# not to machine precision.

# %%
rng = np.random.default_rng(0)
direction = rng.standard_normal(N_PARAMS)
direction /= np.linalg.norm(direction)
theta_check = jnp.asarray(0.02 * rng.standard_normal(N_PARAMS))
value, grad = loss_and_grad(theta_check)
H = 1e-6
fd = (
    float(loss_and_grad(theta_check + H * direction)[0])
    - float(loss_and_grad(theta_check - H * direction)[0])
) / (2 * H)
exact = float(np.asarray(grad) @ direction)
rel = abs(exact - fd) / abs(fd)
print(f"loss {float(value):.6e} at theta = {np.asarray(theta_check)}")
print(f"dL/dv: exact (forward mode) {exact:+.10e}, central FD {fd:+.10e}, relative {rel:.1e}")
# the step sizes held fixed in the derivative cost ~1e-7 here in test mode (~100 steps) and
# ~1.5e-5 in full mode (~2800 steps at rtol = 1e-6)
assert rel < (1e-5 if TEST_MODE else 1e-4), rel

# %% [markdown]
# ## 4. The design
#
# Test mode: a few Adam steps from the uniform profile. Full mode: `jaxfil.fit` (L-BFGS with a
# Wolfe line search, every evaluation through the compiled solve); its Laplace covariance has
# no meaning for a design and is not used. The rotation rate is five times more sensitive to
# the shape coefficients than to the overall activity, and a shape coefficient of 0.2 already
# throws the filament out of the rotating state; so L-BFGS works in whitened coordinates
# $\varphi_j = \theta_j\,\lVert\partial\mathbf{r}/\partial\theta_j\rVert$ (column norms of
# the scaled Jacobian at the uniform profile), in which its first, unit-length step changes
# each residual by about one scale unit.

# %%
t = time.perf_counter()
if TEST_MODE:
    N_STEPS = 16
    # little momentum: the tip moves by ~40 radii per unit of theta, so a few small steps do
    opt = optax.adam(0.02, b1=0.5)
    theta = theta_uniform
    state = opt.init(theta)
    history = []
    for step in range(N_STEPS):
        value, grad = loss_and_grad(theta)
        history.append(float(value))
        print(
            f"Adam step {step}: loss {float(value):.4e}, theta {np.asarray(theta)} "
            f"({time.perf_counter() - t:.1f} s)"
        )
        updates, state = opt.update(grad, state, theta)
        theta = optax.apply_updates(theta, updates)
    history.append(float(loss_and_grad(theta)[0]))
    history = np.asarray(history)
    print(f"final loss {history[-1]:.4e}, theta {np.asarray(theta)}")
    assert history[-1] < 0.2 * history[0], history
else:
    WHITEN = np.linalg.norm(np.asarray(jac0) / SCALE[:, None], axis=0)
    print("whitening (column norms of the scaled Jacobian):", WHITEN)
    res = jaxfil.fit(
        lambda phi: residuals(phi / WHITEN),
        jnp.zeros(N_PARAMS),
        noise_std=1.0,
        max_steps=15,
        gtol=1e-3,  # in whitened units: residuals then move by < 1e-3 scale units
        progress=True,
    )
    theta, history = jnp.asarray(res.params) / WHITEN, res.history
    print(f"fit: {res.n_steps} L-BFGS steps, converged {res.converged}, loss {res.loss:.3e}")
print(f"design took {time.perf_counter() - t:.1f} s")
THETA = theta
obs1, jac1, frames1 = evaluate(THETA)
print("designed theta:", np.asarray(THETA))
print("designed profile s0(n) / s0_uniform:", np.round(np.asarray(profile(THETA)) / S_REF, 4))
print("| observable | uniform | target | designed |")
print("|---|---|---|---|")
names = ("tip x", "tip y") if TEST_MODE else ("Omega", "tip radius")
for name, a, b, c in zip(names, np.asarray(obs0), TARGET, np.asarray(obs1), strict=True):
    print(f"| {name} | {a:.6g} | {b:.6g} | {c:.6g} |")
assert float(jnp.min(profile(THETA))) > 0  # extensile everywhere, by construction
dist0 = np.linalg.norm((np.asarray(obs0) - TARGET) / SCALE)
dist1 = np.linalg.norm((np.asarray(obs1) - TARGET) / SCALE)
assert dist1 < 0.3 * dist0, (dist0, dist1)

# %%
fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), width_ratios=(1, 1, 1.4))
beads = np.arange(1, N + 1)
axes[0].plot(beads, np.full(N, S_REF), "o-", label="uniform")
axes[0].plot(beads, np.asarray(profile(THETA)), "s-", label="designed")
axes[0].set_xlabel("bead n (1 = tethered)")
axes[0].set_ylabel("$s_0(n)$")
axes[0].set_title("activity profile")
axes[0].legend(fontsize=8)
axes[1].semilogy(np.arange(len(history)), history, "o-", ms=4)
axes[1].set_xlabel("Adam step" if TEST_MODE else "L-BFGS step")
axes[1].set_ylabel("loss")
axes[1].set_title("design convergence")
ax = axes[2]
for frames, color, label in ((frames0, "C0", "uniform"), (frames1, "C1", "designed")):
    f = np.asarray(frames)
    if TEST_MODE:
        ax.plot(f[:, -1, 0], f[:, -1, 1], "-", color=color, lw=1, label=f"tip, {label}")
        ax.plot(f[-1, :, 0], f[-1, :, 1], "o-", color=color, ms=3, lw=0.8)
    else:
        ax.plot(f[N_WINDOW:, -1] @ E1, f[N_WINDOW:, -1] @ E2, "-", color=color, lw=1)
        for k in range(N_WINDOW, 2 * N_WINDOW, N_WINDOW // 4):
            ax.plot(f[k] @ E1, f[k] @ E2, "o-", color=color, ms=2, lw=0.6)
        ax.plot([], [], "-", color=color, label=label)
if TEST_MODE:
    ax.plot(*np.asarray(START)[:, :2].T, "k.:", ms=3, lw=0.6, label="start")
    ax.plot(*TARGET, "r*", ms=12, label="target tip")
ax.plot(0, 0, "k^", ms=8)
ax.set_aspect("equal")
ax.set_title("the motion" + ("" if TEST_MODE else " (window, in the rotation plane)"))
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "04_design.png"), dpi=100)

# %% [markdown]
# ## 5. Does the designed filament reach the designed state from scratch? (full mode)
#
# The design started every run from the uniform profile's attractor, and the design runs
# show that the designed rotation is an attractor nearby. Whether a fresh run of the designed
# filament from the perturbed straight shape settles into the same rotation is a separate
# question: in the run recorded for this notebook (N = 12, design after 15 L-BFGS steps) it
# did not within the step budget: the solve reached 100 000 implicit steps by t = 2.04e5, far
# more than the ~9000 steps the uniform filament takes to t = 3e5, so from this start the
# designed filament goes somewhere else (another, stiffer motion) or takes much longer to
# settle. The check is kept, and reports what happens instead of failing the notebook.

# %%
if not TEST_MODE:
    designed_fil = filament(THETA)
    try:
        fresh, fresh_state = settle_from_straight(designed_fil)
    except jaxfil.SolveError as error:
        print(f"the fresh run of the designed filament did not settle: {error}")
    else:
        print(f"designed profile after t = {T_SETTLE:g}: {fresh_state.summary()}")
        w = np.asarray(jaxfil.angular_velocity(designed_fil, fresh.positions[-1]))
        w_hat = w / np.linalg.norm(w)
        tip = np.asarray(fresh.positions[-1, -1] - fresh.positions[-1, 0])
        rho_fresh = np.linalg.norm(tip - (tip @ w_hat) * w_hat)
        print(
            f"|Omega| = {np.linalg.norm(w):.6g} (target {TARGET[0]:.6g}), tip radius "
            f"{rho_fresh:.5g} (target {TARGET[1]:.5g}); axis tilt from the baseline "
            f"{np.degrees(np.arccos(min(1.0, abs(w_hat @ AXIS)))):.2f} deg"
        )

# %% [markdown]
# ## 6. The derivative of the period with respect to the profile (full mode)
#
# The rotating state is a periodic orbit of period $T = 2\pi/\Omega$. `jaxfil.limit_cycle`
# refines it by Newton shooting from the settled state, and `jax.grad` of its period with
# respect to the per-bead stresslet $(N,)$ uses the implicit function theorem at the orbit:
# $\partial T/\partial s_0(n)$ for every bead, at the uniform profile. Two checks:
#
# - the sum over beads equals $dT/ds_0$ for a uniform change, here from the windowed
#   simulation: $dT/ds_0 = -\frac{2\pi}{\Omega^2}\,\frac{\partial\Omega}{\partial\theta_0}
#   \big/ s_0$ from the Jacobian computed in section 1;
# - by the chain rule, $\partial T/\partial\theta_k = \sum_n \partial T/\partial s_0(n)\,
#   s_0(n)\,P_k(x_n)$ against the same simulate-based derivatives for $k = 1, 2$.
#
# The simulate-based numbers differentiate a finite window that starts on the *old* attractor,
# so they include what is left of the transient after one period of relaxation; the
# limit-cycle numbers are those of the orbit itself.
#
# **Off by default** (set `JAXFIL_NOTEBOOK_LIMIT_CYCLE=1` to run it; it adds about four
# minutes on two CPU cores): every Newton iteration carries $3N = 36$ forward-mode tangents
# through a stiff solve over a whole period, and the gradient $N$ more for
# $\partial\varphi_T/\partial\mathbf{p}$. The same computation at these parameters,
# `python experiments/limit_cycle_tethered.py`, measured: 2 Newton iterations (115 s) to
# T = 42068.0, dT/ds0 = -27028.41 by the implicit function theorem against -27028.50 by
# central differences (3.1e-6 relative), and the per-bead gradient in 87 s. The
# simulate-based period derivatives of section 1 are printed below in any case.

# %%
if not TEST_MODE:
    dT_dtheta_sim = -2 * np.pi / float(obs0[0]) ** 2 * np.asarray(jac0[0])
    print(
        f"windowed simulation at the uniform profile: T = 2 pi / Omega = "
        f"{2 * np.pi / float(obs0[0]):.6g}, dT/dtheta = {dT_dtheta_sim}, "
        f"dT/ds0 (uniform change) = {dT_dtheta_sim[0] / S_REF:.6g}"
    )
    # more activity turns the filament faster: the period falls with s0
    assert dT_dtheta_sim[0] < 0

if not TEST_MODE and LIMIT_CYCLE:
    lc_kw = {"tol": 1e-4, "rtol": 1e-7, "atol": 1e-9}

    def period_of(s):
        fil_s = jaxfil.with_parameters(TEMPLATE, stresslet=s)
        return jaxfil.limit_cycle(fil_s, START, PERIOD, **lc_kw).period

    t = time.perf_counter()
    period_lc, dT_ds = jax.value_and_grad(period_of)(jnp.full(N, S_REF))
    dT_ds = np.asarray(dT_ds)
    print(f"limit cycle and its period gradient: {time.perf_counter() - t:.1f} s")
    omega_sim = float(obs0[0])
    dT_dtheta_lc = dT_ds @ (S_REF * np.concatenate([np.ones((N, 1)), BASIS], axis=1))
    print(
        f"period: limit cycle {float(period_lc):.8g}, "
        f"window 2 pi / Omega {2 * np.pi / omega_sim:.8g}"
    )
    print("dT/ds0(n) per bead (IFT):", np.array2string(dT_ds, precision=5))
    print(
        f"sum over beads {dT_ds.sum():.6g}; dT/ds0 uniform from the window "
        f"{dT_dtheta_sim[0] / S_REF:.6g}"
    )
    print("| derivative | limit cycle (IFT) | windowed simulation | relative difference |")
    print("|---|---|---|---|")
    for k in range(N_PARAMS):
        a, b = dT_dtheta_lc[k], dT_dtheta_sim[k]
        print(f"| dT/dtheta_{k} | {a:.6g} | {b:.6g} | {abs(a - b) / abs(a):.1e} |")
    assert abs(float(period_lc) * omega_sim / (2 * np.pi) - 1) < 1e-3
    assert abs(dT_ds.sum() * S_REF / dT_dtheta_sim[0] - 1) < 0.05

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.bar(beads, dT_ds, color="C2")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("bead n (1 = tethered)")
    ax.set_ylabel(r"$\partial T/\partial s_0(n)$")
    ax.set_title(f"period sensitivity of the rotating state (T = {float(period_lc):.4g})")
    fig.tight_layout()
    fig.savefig(os.path.join(OUT, "04_period_sensitivity.png"), dpi=100)

print(f"notebook ran in {time.perf_counter() - T0:.0f} s")
