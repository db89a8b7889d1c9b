"""Params as a pytree: ``vmap`` over physical numbers and ``grad`` with
respect to them, without rebuilding the step (float64)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_batch import SETS  # noqa: E402  (its small bridge section, 2D)

from emps_jax import batch, config, design, fluid
from emps_jax.rollout import Simulation, make_chunk

FRAMES, PER = 12, 10  # 120 steps, the list rebuilt every 10


def case(*extra):
    return config.load("bridge_section_2d", [*SETS, *extra])


def rollout_fn(sim, batched):
    """A jitted chunk of FRAMES frames of PER steps, recording the deck's
    filtered load; the same policy batched or not."""
    k = sim.static.n_bodies - 1
    return jax.jit(
        make_chunk(
            fluid.make_step(sim.static, sim.neighbours, update_list=False),
            sim.neighbours,
            FRAMES,
            PER,
            record_step=lambda s: s.bearings.load[..., k, :],
            batched=batched,
        )
    )


def with_capacity(params, capacity):
    """``params`` with the deck's uplift capacity ``capacity`` deck weights
    (negative: below the dead load, so the bearings give way at once)."""
    k = params.bodies.mass.shape[0] - 1
    weight = params.bodies.mass[k] * 9.81
    br = params.bearings
    cap = br.capacity.at[k].set(capacity * weight)
    return params.replace(bearings=dataclasses.replace(br, capacity=cap))


def test_vmap_over_four_bearing_capacities_equals_four_runs():
    """One compiled step for four capacities set in ``Params`` (no rebuild):
    two below the dead load (the deck drops at once), two above it."""
    capacities = [-2.0, -1.5, -0.5, np.inf]  # deck weights
    sim = Simulation.from_config(case())
    members = [with_capacity(sim.params, c) for c in capacities]
    nbr = sim.allocate(sim.state, 8)
    states, _, rec_b = rollout_fn(sim, True)(
        batch.stack(members), batch.broadcast(sim.state, 4), batch.broadcast(nbr, 4)
    )
    chunk = rollout_fn(sim, False)
    failed = []
    for b, prm in enumerate(members):
        state, _, rec = chunk(prm, sim.state, nbr)
        np.testing.assert_allclose(
            states.particles.x[b], state.particles.x, rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(
            rec_b["steps"][:, :, b], rec["steps"], rtol=1e-12, atol=1e-12
        )
        failed.append(int(state.bearings.failed_step[-1]))
        assert int(states.bearings.failed_step[b, -1]) == failed[-1]
    drop = float(states.bodies.x[0, -1, 1] - states.bodies.x[3, -1, 1])
    print("failed at step", failed, f"deck drop of a failed member {drop:.3g} m")
    # the capacities change the dynamics: the first two fail at step 1 and fall
    assert failed == [1, 1, -1, -1] and drop < -1e-4


def test_vmap_over_four_reservoir_heights_with_their_own_c_equals_four_runs():
    heights = [0.14, 0.18, 0.22, 0.26]
    wb = batch.WaveBatch.build(case(), heights, settle=False)
    c = np.asarray(wb.params.c)
    print("c per member", c.round(3).tolist(), "shared dt", wb.dt)
    assert np.all(np.diff(c) > 0)  # each member its own sound speed (10)
    assert np.allclose(np.asarray(wb.params.dt), wb.dt)
    out = wb.run(FRAMES * PER, FRAMES * PER, rebuild="every", rebuild_every=PER)
    for b, sim in enumerate(wb.sims):
        state, _, rec = rollout_fn(sim, False)(
            sim.params, sim.state, sim.allocate(sim.state, 8)
        )
        np.testing.assert_allclose(
            wb.positions(b), np.asarray(state.particles.x), rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(
            out.load[b], rec["steps"].reshape(-1, 3), rtol=1e-12, atol=1e-9
        )


def test_grad_of_peak_uplift_with_respect_to_a_params_field_matches_differences():
    """d(smooth peak uplift)/dc of a held deck over 120 steps from t = 0.02 s
    (the bore's first contact: the push is 0.07 N/m of the -39 N/m net
    load), reverse mode through the checkpointed rollout, against central
    differences of c (steps of 1e-5 c; 1e-3 c gives 1.4e-4 relative, the
    objective's curvature)."""
    case_ = design.prepare(case(), t_start=0.02)
    setup = design.Setup.of(case_, n_steps=FRAMES * PER, chunk_steps=PER)
    d0 = case_.default

    def peak(c):
        params = case_.params.replace(c=c)
        return design.objective(d0, params, case_.state, case_.nbr, setup)[0]

    c0 = case_.params.c
    value, grad = jax.jit(jax.value_and_grad(peak))(c0)
    h = 1e-5 * float(c0)
    f = jax.jit(peak)
    fd = (f(c0 + h) - f(c0 - h)) / (2 * h)
    print(
        f"value {float(value):.6g} N/m, grad {float(grad):.6g}, differences {float(fd):.6g}"
    )
    assert np.isfinite(float(grad)) and float(grad) != 0.0
    assert float(grad) == pytest.approx(float(fd), rel=1e-6)


def test_params_is_a_pytree_of_arrays():
    sim = Simulation.from_config(case())
    leaves = jax.tree.leaves(sim.params)
    assert all(isinstance(a, jax.Array) for a in leaves)
    again = jax.tree.unflatten(jax.tree.structure(sim.params), leaves)
    assert dataclasses.fields(again) == dataclasses.fields(sim.params)
    doubled = jax.tree.map(lambda a: 2 * a, sim.params)
    assert float(doubled.rho0) == 2 * float(sim.params.rho0)
    assert jnp.shape(sim.params.bodies.mass) == (1,)
