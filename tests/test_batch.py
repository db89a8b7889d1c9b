"""A batch of wave heights (``emps_jax.batch``): vmap over 4 reservoir heights
against 4 separate runs of the ordinary solver, padding, per-member checks,
sharding over two (forced host) devices, and the fragility formula."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from emps_jax import batch, bridge, config
from emps_jax.rollout import SimulationError
from emps_jax.state import Error, Tag

# A small bridge_section_2d variant (under 1000 particles per member): the
# deck 1.3 l0 downstream of the reservoir and 1.3 l0 above still water, so
# that the collapsing column reaches it within a few hundred steps.
SETS = [
    *bridge.SMALL_VARIANT,
    "numerics.collision_distance=0",
    "time.save_dt=0.005",
    "output.plot=false",
]
HEIGHTS = np.linspace(0.14, 0.26, 4)  # m (8 in experiments/design/wave_batch.py)
STEPS_X, STEPS = 200, 600


def small_case(*extra):
    return config.load("bridge_section_2d", [*SETS, *extra])


@pytest.fixture(scope="module")
def batched():
    t0 = time.perf_counter()
    wb = batch.WaveBatch.build(small_case(), HEIGHTS)
    print(f"\nbuild {time.perf_counter() - t0:.1f} s, N = {wb.n_particles}")
    first = wb.run(STEPS_X, 100)
    x200 = [wb.positions(b) for b in range(wb.size)]
    rest = wb.run(STEPS - STEPS_X, 200)
    return wb, first, rest, x200


def test_padding_is_parked_inside_the_domain_and_meets_no_active_particle(batched):
    wb = batched[0]
    sp = wb.sims[0].particles
    l0 = wb.cfg.numerics.l0
    print(
        "particles per member",
        [s.n_particles for s in wb.sims],
        "padding rows",
        wb.n_pad.tolist(),
        f"spacing {wb.pad_spacing / l0:.2f} l0",
    )
    assert wb.n_pad[-1] == 0 and np.all(np.diff(wb.n_pad) <= 0)
    assert wb.n_pad[0] > 100
    x = np.asarray(wb.states.particles.x)
    tag = np.asarray(wb.states.particles.tag)
    idx = np.asarray(wb.nbr.idx)
    n = wb.n_particles
    for b in range(wb.size):
        pad = tag[b] == Tag.INACTIVE
        assert pad.sum() == wb.n_pad[b]
        assert np.all(x[b][pad] > sp.domain_lo) and np.all(x[b][pad] < sp.domain_hi)
        assert np.all(x[b][pad, -1] > wb.cfg.scene.tank[-1])
        # no active row lists a padding row and no padding row an active one
        act_rows = idx[b][~pad]
        listed = act_rows[act_rows < n]
        assert not np.any(pad[listed])
        pad_rows = idx[b][pad]
        assert not np.any(~pad[pad_rows[pad_rows < n]])
    # deck, walls and dummies share their rows with the tallest member: each
    # member's own body rows, shifted by its padding, are the shared ones
    k = wb.body
    rows = np.asarray(wb.static.body_rows)
    for b, sim in enumerate(wb.sims):
        np.testing.assert_array_equal(
            np.asarray(sim.static.body_rows) + wb.n_pad[b], rows
        )
    assert np.all(tag[:, rows] == Tag.RIGID)
    assert wb.states.bodies.x.shape[:1] == (len(HEIGHTS),) and k == 0


def test_vmap_over_4_heights_equals_4_separate_runs(batched):
    wb, first, rest, x200 = batched
    assert not first.error.any() and not rest.error.any()
    rel_x, rel_peak, walls = [], [], []
    for b in range(wb.size):
        ref = batch.separate_run(wb.sims[b], STEPS, 200)
        assert ref["error"] == 0
        x_ref = ref["x_at"][STEPS_X]
        rel_x.append(np.max(np.abs(x200[b] - x_ref)) / np.max(np.abs(x_ref)))
        rel_peak.append(abs(rest.peak_uplift[b] / ref["peak_uplift"] - 1))
        walls.append(ref["wall_s"])
        # the filtered load history too, step by step
        load = np.concatenate([first.load[b], rest.load[b]])
        np.testing.assert_allclose(load, ref["load"], rtol=1e-6, atol=1e-9 * 40)
    peaks = rest.peak_uplift / rest.weight
    print("peak uplift / W per member", np.round(peaks, 4).tolist())
    print("max relative position error after 200 steps", max(rel_x))
    print("max relative peak-uplift error over 600 steps", max(rel_peak))
    print(
        f"batched {first.wall_s + rest.wall_s:.1f} s (compile {first.compile_s:.1f} s), "
        f"separate {sum(walls):.1f} s in all; rebuilds {first.rebuilds + rest.rebuilds}"
    )
    assert max(rel_x) < 1e-9
    assert max(rel_peak) < 1e-3
    # the members differ: a mix-up of members could not pass
    assert np.ptp(peaks) > 0.5 and peaks.max() > 0


def test_each_member_checks_its_own_stale_list():
    """A list rebuilt only every 400 steps goes stale in the dam break but not
    in still water (h0 = h1): the flags are per member, and the run names
    them."""
    wb = batch.WaveBatch.build(small_case(), [0.08, 0.26])
    with pytest.raises(SimulationError, match="STALE_LIST"):
        wb.run(400, 400, rebuild="every", rebuild_every=400)
    wb = batch.WaveBatch.build(small_case(), [0.08, 0.26])
    out = wb.run(400, 400, rebuild="every", rebuild_every=400, stop_on_error=False)
    print("error flags per member", [repr(Error(int(e))) for e in out.error])
    assert out.error[1] & Error.STALE_LIST
    assert not out.error[0] & Error.STALE_LIST


def test_an_overflowing_list_is_widened_and_the_chunk_rerun():
    wb = batch.WaveBatch.build(small_case(), [0.14, 0.26], extra_capacity=0)
    ref = batch.separate_run(wb.sims[1], 100, 100)
    # squeeze the allocated width below what a rebuild needs
    nbr = wb.nbr
    wb.nbr = nbr.set(idx=nbr.idx[..., :8], max_occupancy=8)
    out = wb.run(100, 100)
    print("reallocations", out.reallocations, "width", wb.nbr.idx.shape[-1])
    assert out.reallocations >= 1 and wb.nbr.idx.shape[-1] > 8
    np.testing.assert_allclose(wb.positions(1), ref["x"], rtol=0, atol=1e-12)


SHARDED = textwrap.dedent(
    """
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from emps_jax import batch, config
    cfg = config.load("bridge_section_2d", {sets!r})
    hs = [0.14, 0.18, 0.22, 0.26]
    a = batch.WaveBatch.build(cfg, hs)
    b = batch.WaveBatch.build(cfg, hs, devices=jax.devices()[:1])
    ra, rb = a.run(150, 75), b.run(150, 75)
    print("devices", len(jax.devices()), "mesh", a.mesh)
    print("sharding", a.states.particles.x.sharding)
    assert a.mesh is not None and a.mesh.size == 2 and b.mesh is None
    assert len(a.states.particles.x.sharding.device_set) == 2
    dx = np.max(np.abs(np.asarray(a.states.particles.x) - np.asarray(b.states.particles.x)))
    print("max |x_sharded - x_single|", dx)
    assert dx < 1e-12
    assert np.allclose(ra.peak_uplift, rb.peak_uplift, rtol=1e-12)
    print("OK")
    """
)


def test_batch_axis_sharded_over_two_host_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    env["JAX_PLATFORMS"] = "cpu"
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", SHARDED.format(sets=SETS)],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        timeout=600,
    )
    print(out.stdout, out.stderr[-2000:])
    assert out.returncode == 0 and "OK" in out.stdout


def test_fragility_is_the_lognormal_cdf_of_the_peak():
    peak = np.asarray([-1.0, 0.0, 0.1, 0.5, 1.0, 3.0])
    p = batch.fragility(peak, median=0.5, beta=0.4)
    ref = stats.lognorm(s=0.4, scale=0.5).cdf(np.maximum(peak, 0))
    print("P_fail", p)
    np.testing.assert_allclose(p, ref, rtol=1e-12, atol=1e-15)
    assert p[3] == pytest.approx(0.5) and p[0] == p[1] == 0
    assert np.all(np.diff(p) >= 0)
