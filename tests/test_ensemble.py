"""Ensemble design objectives (``design.prepare_ensemble``): members of
several reservoir heights and jittered starts, stepped as one ``vmap``ped
batch, whose objective and gradient are the means of the members' own
(float64)."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_batch import SETS  # noqa: E402  (its small bridge section, 2D)

from emps_jax import config
from emps_jax import design as D

HEIGHTS, SEEDS = [0.22, 0.22, 0.26], [1, 2, 1]
T_START, STEPS, CHUNK = 0.03, 150, 25  # s: the column's first push on the deck
OBJ = D.Objective(temperature=0.2)


def case(*extra):
    return config.load("bridge_section_2d", [*SETS, "scene.jitter=0.05", *extra])


@pytest.fixture(scope="module")
def ensemble():
    return D.prepare_ensemble(case(), HEIGHTS, SEEDS, t_start=T_START)


def test_ensemble_value_and_gradient_are_the_means_of_the_members(ensemble):
    d0 = ensemble.default
    setup = D.Setup.of(ensemble, STEPS, CHUNK)
    assert setup.batched and ensemble.members == 3
    (value, aux), grad = D.value_and_grad(setup, OBJ)(d0, *ensemble.start)
    assert not bool(aux["overflow"]) and not np.any(np.asarray(aux["error"]))
    one = D.value_and_grad(D.Setup.of(ensemble.member(0), STEPS, CHUNK), OBJ)
    values, grads = [], []
    for b in range(ensemble.members):
        (v, a), g = one(d0, *ensemble.member(b).start)
        assert int(a["error"]) == 0
        values.append(float(v))
        grads.append(np.asarray([float(getattr(g, k)) for k in D.FIELDS]))
    print("members' J", np.round(values, 4).tolist(), "mean", float(value))
    print("members' dJ/d(depth, clearance, overhang)", np.round(grads, 1).tolist())
    np.testing.assert_allclose(
        np.asarray(aux["smooth_peak_uplift"]), values, rtol=1e-9, atol=0
    )
    assert float(value) == pytest.approx(np.mean(values), rel=1e-9)
    mean_grad = np.mean(grads, axis=0)
    got = np.asarray([float(getattr(grad, k)) for k in D.FIELDS])
    np.testing.assert_allclose(
        got, mean_grad, rtol=1e-7, atol=1e-9 * abs(mean_grad).max()
    )
    # the members differ: by the jitter (same h0) and by the height
    for b in (1, 2):
        assert abs(values[b] - values[0]) > 1e-6 * abs(values[0])
        assert abs(grads[b][0] - grads[0][0]) > 1e-6 * abs(grads[0][0])
    assert np.all(np.isfinite(got)) and abs(got[0]) > 0


def test_the_gathering_adjoint_gives_the_batched_gradient(ensemble):
    # vmap of the custom_vjp pair sums, chunk checkpoints: the same gradient
    d0 = ensemble.default
    plain = D.Setup.of(ensemble, 50, CHUNK)
    gathered = D.Setup.of(ensemble, 50, CHUNK, "chunk", adjoint="gather")
    (v1, _), g1 = D.value_and_grad(plain, OBJ)(d0, *ensemble.start)
    (v2, _), g2 = D.value_and_grad(gathered, OBJ)(d0, *ensemble.start)
    assert float(v2) == pytest.approx(float(v1), rel=1e-13)
    for k in D.FIELDS:
        a, b = float(getattr(g1, k)), float(getattr(g2, k))
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12), k


def test_sub_ensembles_and_members_keep_the_layout(ensemble):
    sub = ensemble.members_of([0, 2])
    assert sub.members == 2
    np.testing.assert_array_equal(
        np.asarray(sub.state.particles.x[1]), np.asarray(ensemble.state.particles.x[2])
    )
    one = ensemble.member(1)
    assert one.members == 0 and one.state.particles.x.ndim == 2
    # jittered members of one height start apart, by at most jitter l0
    x0, x1 = (np.asarray(ensemble.sim.sims[b].particles.x) for b in (0, 1))
    shift = np.abs(x0 - x1).max() / ensemble.cfg.numerics.l0
    print(f"largest start difference of two seeds {shift:.3f} l0")
    assert 0 < shift <= 2 * 0.05 + 1e-12
    with pytest.raises(ValueError, match="member 3 of an ensemble of 3"):
        ensemble.member(3)
    with pytest.raises(ValueError, match="take a case of one start|one start"):
        ensemble.as_dtype(jnp.float32)


def test_seeds_need_a_jitter_and_one_per_member():
    plain = config.load("bridge_section_2d", SETS)
    with pytest.raises(ValueError, match="set scene.jitter > 0"):
        D.prepare_ensemble(plain, [0.22, 0.22], seeds=[1, 2])
    with pytest.raises(ValueError, match="3 seeds for 2 heights"):
        D.prepare_ensemble(case(), [0.22, 0.26], seeds=[1, 2, 3])
