# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # jaxfil quick start
#
# A minimally active filament (Laskar & Adhikari 2015): a chain of spheres joined by springs,
# resisting bending, in a Stokes fluid, each sphere carrying an active stresslet along the local
# tangent. This notebook builds the model, looks at its velocities and flow field, and checks
# one of its symmetries. Set `JAXFIL_TEST_MODE=1` to run it at reduced size (the test suite does).

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib

if os.environ.get("JAXFIL_TEST_MODE"):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt

import jaxfil

TEST_MODE = bool(os.environ.get("JAXFIL_TEST_MODE"))
N = 12 if TEST_MODE else 32
OUT = os.environ.get("JAXFIL_NOTEBOOK_OUTPUT", ".")

# %% [markdown]
# ## The model
# Defaults are the paper's: $k = 1$, $b_0 = 4a$, $\bar\kappa = 0.4$, $\eta = 1/6$ (so that
# $6\pi\eta a = \pi$). $s_0 > 0$ is extensile. The activity number is
# $\mathcal{A}_s = L s_0/\kappa$ with $\kappa = \bar\kappa/b_0$.

# %%
fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.3)
print("A_s =", float(fil.activity_number))
r = jaxfil.straight(N, fil.bond_length, perturbation=0.5, seed=0)
v = fil.velocity(r)
print("max |V| =", float(jnp.abs(v).max()))

# %% [markdown]
# A straight extensile filament only stretches along its axis; its centre of mass stays put.

# %%
straight = jaxfil.straight(N)
v0 = fil.velocity(straight)
assert float(jnp.abs(v0[:, 1:]).max()) < 1e-14
assert float(jnp.abs(v0.mean(axis=0)).max()) < 1e-14
print("end beads move apart at", float(v0[-1, 0] - v0[0, 0]))

# %% [markdown]
# ## Flow field around a bent filament (paper Fig. 2)

# %%
bent = jaxfil.arc(N, 4.0, radius=3.0 * N)
centre = bent.mean(axis=0)
g = 24 if TEST_MODE else 80
xs = jnp.linspace(centre[0] - 30, centre[0] + 30, g)
ys = jnp.linspace(centre[1] - 30, centre[1] + 30, g)
X, Y = jnp.meshgrid(xs, ys)
points = jnp.stack([X.ravel(), Y.ravel(), jnp.zeros(X.size)], axis=1)
flow = fil.flow(bent, points)
speed = jnp.linalg.norm(flow, axis=1).reshape(X.shape)
fig, ax = plt.subplots(figsize=(6, 5))
ax.pcolormesh(X, Y, jnp.log10(speed), shading="auto", cmap="magma")
ax.streamplot(
    xs.__array__(),
    ys.__array__(),
    flow[:, 0].reshape(X.shape).__array__(),
    flow[:, 1].reshape(X.shape).__array__(),
    color="w",
    density=1.0,
    linewidth=0.6,
)
ax.plot(bent[:, 0], bent[:, 1], "o", color="c", ms=4)
ax.set_aspect("equal")
ax.set_title("extensile filament, log10 |v|")
fig.savefig(os.path.join(OUT, "01_quickstart_flow.png"), dpi=100)

# %% [markdown]
# ## Exact Jacobians
# `jax.jacfwd` of the velocity gives the linear stability matrix of any state.

# %%
J = jax.jacfwd(fil.velocity)(straight).reshape(3 * N, 3 * N)
eigenvalues = jnp.linalg.eigvals(J)
print("largest real parts:", jnp.sort(eigenvalues.real)[-8:])
