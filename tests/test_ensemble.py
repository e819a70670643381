"""`simulate_ensemble`: a vmapped batch equals the per-member `simulate` runs."""

import diffrax
import jax
import numpy as np
import pytest

import jaxfil

N = 8


def _members():
    return [jaxfil.ActiveFilament(n_beads=N, stresslet=s0) for s0 in (0.0, 0.2, 0.4)]


def test_vmapped_deterministic_batch_equals_member_runs():
    fils = _members()
    r0 = jaxfil.straight(N, perturbation=0.05, seed=3)
    kwargs = dict(n_saves=3, solver=diffrax.Tsit5(), rtol=1e-8, atol=1e-10)
    batch = jaxfil.simulate_ensemble(fils, r0, 2.0, **kwargs)
    assert batch.positions.shape == (3, 3, N, 3)
    assert batch.t.shape == (3, 3)
    for b, fil in enumerate(fils):
        one = jaxfil.simulate(fil, r0, 2.0, **kwargs)
        np.testing.assert_allclose(batch.positions[b], one.positions, rtol=0, atol=1e-12)
        assert int(batch.stats["num_steps"][b]) == one.stats["num_steps"]
    # different activities give different shapes: the members really are distinct
    assert float(np.max(np.abs(batch.positions[2, -1] - batch.positions[0, -1]))) > 1e-6


def test_vmapped_brownian_batch_equals_member_runs_with_the_same_seeds():
    fil = _members()[1]
    r0 = jaxfil.straight(N, perturbation=0.0)
    seeds = [11, 12, 13, 14]
    batch = jaxfil.simulate_ensemble(fil, r0, 0.5, keys=seeds, temperature=0.05, dt=0.05, n_saves=2)
    assert batch.positions.shape == (4, 2, N, 3)
    for b in (0, 3):
        one = jaxfil.simulate(fil, r0, 0.5, key=seeds[b], temperature=0.05, dt=0.05, n_saves=2)
        np.testing.assert_allclose(batch.positions[b], one.positions, rtol=0, atol=1e-12)
    # distinct seeds, distinct noise
    assert float(np.max(np.abs(batch.positions[0, -1] - batch.positions[1, -1]))) > 1e-4


def test_ensemble_bad_arguments_raise_value_error_naming_them():
    fils = _members()
    r0 = jaxfil.straight(N)
    with pytest.raises(ValueError, match="positions0"):
        jaxfil.simulate_ensemble(fils, np.zeros((N + 1, 3)), 1.0)
    with pytest.raises(ValueError, match="disagree"):
        jaxfil.simulate_ensemble(fils, np.stack([r0, r0]), 1.0)
    with pytest.raises(ValueError, match="keys"):
        jaxfil.simulate_ensemble(fils[0], r0, 1.0, temperature=0.1)
    with pytest.raises(ValueError, match="static settings"):
        jaxfil.stack_filaments([fils[0], jaxfil.ActiveFilament(n_beads=N, boundary="tethered")])
    with pytest.raises(ValueError, match="filaments"):
        jaxfil.stack_filaments([])
    with pytest.raises(ValueError, match="keys"):
        jaxfil.simulate_ensemble(fils[0], r0, 1.0, temperature=0.1, keys=jax.numpy.zeros((2, 2)))
