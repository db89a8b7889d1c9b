"""The bearings (``bearings.py``): the load filter and rule (16)."""

import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import bearings


def test_filter_weight_and_its_response_to_a_step_load():
    assert bearings.filter_weight(1e-4, 0.0) == 1.0  # raw load
    alpha = bearings.filter_weight(1e-4, 2e-3)
    assert alpha == pytest.approx(1e-4 / 2.1e-3)
    load, force = jnp.asarray([0.0, -5.0]), jnp.asarray([2.0, 3.0])
    for k in range(1, 40):
        load = bearings.low_pass(load, force, alpha)
        # exponential approach: F + (L0 - F)(1 - alpha)^k
        expect = force + (jnp.asarray([0.0, -5.0]) - force) * (1 - alpha) ** k
        np.testing.assert_allclose(load, expect, rtol=1e-12)


def test_rule_16_compares_the_filtered_load_and_peaks_count_only_while_held():
    prm = bearings.BearingParams(
        capacity=jnp.asarray([1.0]),
        shear_capacity=jnp.asarray([jnp.inf]),
        alpha=jnp.asarray(0.5),
    )
    b = bearings.Bearings.create([True], load=jnp.zeros((1, 3)))
    # a raw uplift of 1.5 filtered with alpha 1/2: 0.75, 1.125 -> fails at step 2
    uplift = jnp.asarray([[0.0, 0.0, 1.5]])
    b = bearings.update(b, prm, uplift, jnp.int32(0), 3)
    assert bool(b.held[0]) and float(b.load[0, 2]) == pytest.approx(0.75)
    b = bearings.update(b, prm, uplift, jnp.int32(1), 3)
    assert not bool(b.held[0]) and int(b.failed_step[0]) == 2
    assert float(b.peak_uplift[0]) == pytest.approx(1.125)
    # once failed, larger loads do not move the peaks
    b = bearings.update(b, prm, 10 * uplift, jnp.int32(2), 3)
    assert float(b.peak_uplift[0]) == pytest.approx(1.125)
    lines = bearings.summary(b, prm, 0.001, [0.5])
    assert "FAILED at t = 0.002 s (step 2)" in lines[0] and "+2.250 W" in lines[0]


def test_a_free_body_has_no_bearing_line():
    prm = bearings.BearingParams(
        jnp.asarray([jnp.inf]), jnp.asarray([jnp.inf]), jnp.asarray(1.0)
    )
    b = bearings.Bearings.create([False])
    b = bearings.update(b, prm, jnp.ones((1, 3)) * 1e9, jnp.int32(0), 2)
    assert bearings.summary(b, prm, 1e-3, [1.0]) == []
    assert int(b.failed_step[0]) == -1
