"""Rollout mechanics on a tiny dam break (a / l0 = 10), float64."""

import dataclasses

import numpy as np
import pytest

from emps_jax import config, io
from emps_jax.rollout import Simulation, SimulationError
from emps_jax.state import Error

TINY = [
    "numerics.l0=0.005715",
    "time.t_end=0.04",
    "time.save_dt=0.01",
    "time.frames_per_chunk=2",
    "scene.tank=[0.3429, 0.1715]",
]


def tiny(*extra):
    return Simulation.from_config(config.load("dam_break_2d", TINY + list(extra)))


def collect(sim):
    return sim.run_to_arrays()[0]


def test_chunked_scan_equals_stepping_one_at_a_time():
    sim = tiny()
    start = sim.state
    frames = collect(sim)
    ref = Simulation.from_config(sim.cfg)
    state = ref.run_steps(int(sim.state.step))
    assert int(state.step) == int(sim.state.step) == 4 * sim.save_every
    np.testing.assert_allclose(
        np.asarray(state.particles.x),
        np.asarray(sim.state.particles.x),
        rtol=0,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        frames["x"][-1], np.asarray(sim.state.particles.x), atol=0
    )
    assert frames["x"].shape[0] == 5  # frames at t = 0, 0.01, ..., 0.04
    assert not np.allclose(frames["x"][0], frames["x"][-1])  # it moved
    assert start.particles.x.shape == sim.state.particles.x.shape


def test_overflow_reallocates_and_matches_a_large_list():
    small = tiny("numerics.capacity_multiplier=1.0")
    out_small = collect(small)
    assert small.reallocations >= 1  # the collapse packs particles: the list overflowed
    big = tiny()
    big.extra_capacity = 40
    out_big = collect(big)
    assert big.reallocations == 0
    np.testing.assert_allclose(out_small["x"], out_big["x"], rtol=0, atol=1e-10)


def test_instability_stops_with_message_and_keeps_frames():
    sim = tiny("numerics.dt=0.002", "numerics.allow_unstable_dt=true", "time.t_end=0.3")
    frames = []
    with pytest.raises(SimulationError) as err:
        sim.run(on_frames=frames.append, progress=False)
    msg = str(err.value)
    print(msg)
    assert "run stopped at t =" in msg and "try numerics.dt = 0.001" in msg
    kept = np.concatenate([f.step for f in frames]) if frames else np.array([0])
    assert np.all(np.concatenate([f.error for f in frames]) == 0)
    assert kept[0] == 0  # the first frame was handed over before the error


def test_float32_runs_and_stays_close_to_float64():
    a = collect(tiny("numerics.dtype=float32"))
    b = collect(tiny())
    assert a["x"].dtype == np.float32
    fl = tiny().particles.tag == 0
    err = np.abs(a["x"][-1][fl] - b["x"][-1][fl]).max()
    print(f"float32 vs float64 after 0.04 s: max position difference {err:.2e} m")
    assert (
        err < 0.5 * 0.005715
    )  # chaotic divergence stays below half a spacing this early


@pytest.mark.parametrize("scheme", ["paper", "stabilised"])
def test_restore_continues_exactly(scheme):
    sets = (f"numerics.scheme='{scheme}'",)
    whole = tiny(*sets)
    out = collect(whole)
    part = tiny(*sets)
    first = collect(tiny("time.t_end=0.02", *sets))
    last = {k: None if v is None else v[-1] for k, v in first.items() if k != "t"}
    assert (last["diffused"] is None) == (scheme == "paper")
    part.restore(io.Frame.from_dict(last))
    rest = collect(part)
    np.testing.assert_allclose(rest["x"][-1], out["x"][-1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(rest["n"][-1], out["n"][-1], rtol=1e-12)


def test_body_without_fluid_falls_freely():
    # a box in air, far from the only fluid (a small block in a corner)
    sim = Simulation.from_config(
        config.from_dict(
            {
                "scene": {
                    "tank": [0.3, 0.3],
                    "fluid": [{"min": [0, 0], "max": [0.03, 0.03]}],
                    "bodies": [
                        {"min": [0.15, 0.2], "max": [0.2, 0.23], "density": 700.0}
                    ],
                },
                "numerics": {"l0": 0.005},
                "time": {"t_end": 0.1, "save_dt": 0.02, "frames_per_chunk": 5},
            }
        )
    )
    frames = collect(sim)
    t = frames["step"] * sim.dt
    z = frames["body_x"][:, 0, 1]
    np.testing.assert_allclose(z - z[0], -0.5 * 9.81 * t**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frames["body_v"][:, 0, 1], -9.81 * t, atol=1e-12)
    np.testing.assert_allclose(
        frames["body_q"][:, 0], [[1, 0, 0, 0]] * len(t), atol=1e-14
    )
    body = sim.particles.body >= 0
    np.testing.assert_allclose(
        frames["x"][-1][body, 1] - frames["x"][0][body, 1],
        -0.5 * 9.81 * t[-1] ** 2,
        atol=1e-12,
    )
    # the force of (13) is the weight
    mass = float(sim.params.bodies.mass[0])
    np.testing.assert_allclose(frames["body_force"][-1, 0, 1], -mass * 9.81, rtol=1e-12)


def test_skipping_dummy_and_wall_rows_changes_nothing_but_dummy_n():
    """The step evaluates only the rows it needs (moving particles; walls for
    number density); the full-row step gives the same motion to round-off."""
    import jax

    from emps_jax import fluid
    from emps_jax.state import Tag

    sim = tiny()
    nbr = sim.neighbours.allocate(sim.state.particles.x)
    every_row = dataclasses.replace(sim.static, rows=None)
    fast = jax.jit(fluid.make_step(sim.static, sim.neighbours))
    full = jax.jit(fluid.make_step(every_row, sim.neighbours))
    a = b = (sim.state, nbr)
    for _ in range(20):
        a, b = fast(sim.params, *a), full(sim.params, *b)
    moving, walls = fluid.row_counts(sim.particles.tag)
    assert moving < walls < sim.n_particles  # rows really were skipped
    # round-off: the row count changes the order of the reductions' sums
    # (pressures of ~1e3 Pa then differ by up to 6e-14 relative)
    for name, rtol, atol in (("x", 0, 1e-12), ("v", 0, 1e-12), ("p", 1e-12, 0)):
        np.testing.assert_allclose(
            getattr(a[0].particles, name),
            getattr(b[0].particles, name),
            rtol=rtol,
            atol=atol,
        )
    dummy = sim.particles.tag == Tag.DUMMY
    np.testing.assert_allclose(a[0].particles.n[~dummy], b[0].particles.n[~dummy])
    # with in-step rebuilds off (for vmap), the same while nothing moved skin/2;
    # many more steps on the same list raise the stale-list flag
    fixed = jax.jit(fluid.make_step(every_row, sim.neighbours, update_list=False))
    c = (sim.state, nbr)
    for _ in range(20):
        c = fixed(sim.params, *c)
    np.testing.assert_allclose(c[0].particles.x, b[0].particles.x, rtol=0, atol=1e-12)
    assert int(c[0].error) == 0
    for _ in range(400):
        c = fixed(sim.params, *c)
    assert int(c[0].error) & int(Error.STALE_LIST)


def test_strip_builder_run_equals_jax_md_run():
    """A whole chunked run (rebuilds inside the step, reallocation as needed)
    with the strip builder gives jax-md's run to round-off: the lists hold the
    same pairs, only their order in a row differs."""
    a = tiny("numerics.neighbour_builder='strips'")
    b = tiny("numerics.neighbour_builder='jax-md'")
    assert a.neighbours.builder == "strips" and b.neighbours.builder == "jax-md"
    fa, fb = collect(a), collect(b)
    assert int(a.state.rebuilds) == int(b.state.rebuilds) > 4
    scale = np.max(np.abs(fb["v"]))
    err = np.max(np.abs(fa["v"] - fb["v"])) / scale
    print(f"max velocity difference {err:.1e} of the largest speed")
    assert err < 1e-9
    np.testing.assert_allclose(fa["x"], fb["x"], rtol=0, atol=1e-12)


def test_settling_with_an_overflowing_list_ends_where_a_large_list_ends():
    """The settling is driven by the one host driver: a list too small for
    the settling's packing is widened and the frame re-run from its start,
    so the settled state equals that of a list large enough from the start
    (it used to keep the state computed with the overflowed list)."""
    sets = ["time.settle=0.02", "time.settle_damping=0.05"]
    small = tiny(*sets)
    nbr = small.allocate(small.state, 0)
    small.nbr = nbr.set(idx=nbr.idx[:, :6], max_occupancy=6)
    small.settle()
    big = tiny(*sets)
    big.extra_capacity = 40
    big.settle()
    assert small.reallocations >= 1 and big.reallocations == 0
    np.testing.assert_allclose(
        small.state.particles.x, big.state.particles.x, rtol=0, atol=1e-12
    )
    assert int(small.state.step) == 0 and int(small.state.error) == 0
