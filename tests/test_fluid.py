"""The E-MPS step (``fluid.py``) against exact values: the equation of state
(8) with the density (9), free fall of a lone particle, momentum of the
P_i + P_j gradient (2), and params read at call time (no new compilation)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import config, fluid, kernels
from emps_jax.rollout import Simulation
from emps_jax.state import Error, Tag


def test_pressure_is_c2_times_the_density_excess_of_9_and_never_negative():
    n0, rho0, c = 12.5, 1000.0, 20.0
    n = jnp.asarray([n0, 1.01 * n0, 0.9 * n0, 1.01 * n0])
    has = jnp.asarray([True, True, True, False])  # the last: a dummy
    p = fluid.pressure(n, n0, rho0, c, has)
    np.testing.assert_allclose(p, [0.0, c * c * rho0 * 0.01, 0.0, 0.0], rtol=1e-12)
    assert float(fluid.density(1.01 * n0, n0, rho0)) == pytest.approx(1010.0)


def lone_particle(*extra):
    """One fluid particle high in an empty tank, out of every wall's reach."""
    return Simulation.from_config(
        config.from_dict(
            {
                "scene": {
                    "tank": [0.3, 0.3],
                    "fluid": [{"min": [0.14, 0.24], "max": [0.155, 0.255]}],
                    "hydrostatic_start": False,
                },
                "physics": {"u_max": 2.0},
                "numerics": {"l0": 0.01, "collision_distance": 0.0},
                "time": {"t_end": 0.02, "save_dt": 0.01},
                **dict(extra),
            }
        )
    )


def test_a_lone_particle_falls_as_the_predictor_corrector_says():
    """u* = u + dt g, r* = r + dt u*: after k steps z = z0 - g dt^2 k(k+1)/2,
    w = -g dt k, exactly (no neighbour, P = 0)."""
    sim = lone_particle()
    fl = np.asarray(sim.particles.tag) == Tag.FLUID
    assert fl.sum() == 1
    k = 30
    state = sim.run_steps(k)
    dt, g = sim.dt, sim.cfg.physics.g
    z0 = sim.particles.x[fl, 1][0]
    z = float(state.particles.x[fl, 1][0])
    assert z == pytest.approx(z0 - g * dt * dt * k * (k + 1) / 2, rel=0, abs=1e-13)
    assert float(state.particles.v[fl, 1][0]) == pytest.approx(-g * dt * k, abs=1e-13)
    assert float(state.particles.p[fl][0]) == 0.0


def test_params_are_read_at_call_time_without_a_new_compilation():
    sim = lone_particle()
    traces = []

    def counted(params, state, nbr):
        traces.append(1)
        return step(params, state, nbr)

    step = fluid.make_step(sim.static, sim.neighbours)
    jitted = jax.jit(counted)
    nbr = sim.allocate(sim.state, 0)
    moon = sim.params.replace(gravity=sim.params.gravity / 6.0)
    earth_v = jitted(sim.params, sim.state, nbr)[0].particles.v
    moon_v = jitted(moon, sim.state, nbr)[0].particles.v
    fl = np.asarray(sim.particles.tag) == Tag.FLUID
    assert float(earth_v[fl, 1][0]) == pytest.approx(6 * float(moon_v[fl, 1][0]))
    assert len(traces) == 1


def test_the_p_i_plus_p_j_gradient_conserves_momentum():
    """sum_i <grad P>_i = 0 over a cloud of fluid particles: the pair terms
    of (2) with P_i + P_j are antisymmetric in i, j."""
    rng = np.random.default_rng(3)
    l0, re = 0.01, 0.021
    x = (
        np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2) * l0
    ).astype(float)
    x = jnp.asarray(x + rng.uniform(-0.2, 0.2, x.shape) * l0)
    n = x.shape[0]
    d = jnp.sqrt(jnp.sum((x[:, None] - x[None]) ** 2, -1))
    idx = jnp.where((d < re) & (d > 0), jnp.arange(n)[None], n)
    idx = jnp.sort(idx, axis=1)
    tag = jnp.zeros(n, jnp.int8)
    p = jnp.asarray(rng.uniform(0, 500.0, n))
    ref = kernels.lattice_reference(2, l0, re)
    grad = kernels.pressure_gradient(x, idx, tag, p, re, ref, l0)
    scale = float(jnp.max(jnp.abs(grad)))
    total = np.asarray(jnp.sum(grad, axis=0))
    print("largest |grad P|", scale, "sum over particles", total)
    assert scale > 1e3
    assert np.all(np.abs(total) < 1e-12 * scale * n)


def small_column(*overrides):
    cfg = config.load(
        "dam_break_2d",
        ["numerics.l0=0.0057", "time.t_end=0.02", "output.plot=false", *overrides],
    )
    return Simulation.from_config(cfg)


def thrown_out(sim):
    """The state after one step with a fluid particle k from the middle of
    the column then placed outside the domain; returns (state, list, k,
    the step, k's place in the column)."""
    step = jax.jit(fluid.make_step(sim.static, sim.neighbours))
    state, nbr = step(sim.params, sim.state, sim.allocate(sim.state, 0))
    fl = np.nonzero(np.asarray(sim.particles.tag) == Tag.FLUID)[0]
    k = int(fl[len(fl) // 2])
    inside = state.particles.x[k]
    x = state.particles.x.at[k, 0].set(-1.0)
    state = state.replace(particles=state.particles.replace(x=x))
    return state, sim.neighbours.rebuild(x, nbr), k, step, inside


def test_an_escaped_particle_is_dropped_and_takes_part_in_no_sum():
    sim = small_column()
    state, nbr, k, step, inside = thrown_out(sim)
    state, nbr = step(sim.params, state, nbr)
    pt = state.particles
    assert int(state.error) == 0 and int(state.dropped) == 1
    assert int(pt.tag[k]) == Tag.INACTIVE and float(jnp.abs(pt.v[k]).max()) == 0.0
    lo, hi = sim.params.domain_lo, sim.params.domain_hi
    assert bool(jnp.all((pt.x[k] >= lo) & (pt.x[k] <= hi)))  # parked in the box

    # moved back into the middle of the water, it still changes no other
    # particle's step: it is in their lists but in none of their sums
    def next_step(x_k, tag_k):
        p = pt.replace(x=pt.x.at[k].set(x_k), tag=pt.tag.at[k].set(tag_k))
        s = state.replace(particles=p)
        return step(sim.params, s, sim.neighbours.rebuild(p.x, nbr))[0].particles

    others = np.arange(len(pt.tag)) != k
    parked = next_step(pt.x[k], Tag.INACTIVE)
    amid = next_step(inside, Tag.INACTIVE)
    alive = next_step(inside, Tag.FLUID)  # the control: a fluid particle there
    for name in ("x", "v", "p", "n"):
        a, b = getattr(parked, name)[others], getattr(amid, name)[others]
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13, err_msg=name)
    assert float(jnp.abs(alive.p[others] - parked.p[others]).max()) > 1.0


@pytest.mark.parametrize(
    "overrides", [["numerics.on_escape='stop'"], ["numerics.max_dropped=0"]]
)
def test_escape_stops_the_run_when_dropping_is_off_or_used_up(overrides):
    sim = small_column(*overrides)
    state, nbr, k, step, _ = thrown_out(sim)
    state, _ = step(sim.params, state, nbr)
    assert int(state.error) & Error.ESCAPED and int(state.dropped) == 0
    assert int(state.particles.tag[k]) == Tag.FLUID


def particles_after(*overrides, steps: int = 40):
    """small_column's particles after ``steps`` steps."""
    sim = small_column(*overrides)
    step = jax.jit(fluid.make_step(sim.static, sim.neighbours))
    state, nbr = sim.state, sim.allocate(sim.state, 0)
    for _ in range(steps):
        state, nbr = step(sim.params, state, nbr)
    return state.particles


def test_rounded_positions_are_float32s_and_track_a_float32_run():
    # numerics.round_positions: a float64 run keeping float32's positions
    def positions(*overrides):
        return np.asarray(particles_after(*overrides).x, np.float64)

    rounded = positions("numerics.round_positions=float32")
    np.testing.assert_array_equal(rounded, rounded.astype(np.float32))
    single = positions("numerics.dtype=float32")
    double = positions()
    # a rounding decision flips now and then (one float32 ulp), but most
    # coordinates are float32's exactly, where float64's nearly never are
    same_rounded = np.mean(rounded == single)
    same_double = np.mean(double == single)
    off_rounded, off_double = (np.abs(a - single).mean() for a in (rounded, double))
    print("coordinates equal to float32's:", same_rounded, same_double)
    print("mean |x - x_float32|, m: rounded", off_rounded, "float64", off_double)
    assert same_rounded > 0.75 and same_double < 0.1  # measured 0.89, 0.0
    assert off_rounded < 0.2 * off_double  # measured 0.09


def test_rounding_positions_is_refused_for_a_float32_run():
    with pytest.raises(config.ConfigError, match="numerics.round_positions"):
        small_column("numerics.round_positions=float32", "numerics.dtype=float32")


def test_float64_positions_keep_a_float32_run_nearer_float64():
    # numerics.positions = "float64": positions and each pair's x_j - x_i
    # in float64, the rest of a float32 run in float32
    mixed = particles_after("numerics.dtype=float32", "numerics.positions=float64")
    assert mixed.x.dtype == jnp.float64
    assert {a.dtype for a in (mixed.v, mixed.p, mixed.n)} == {jnp.dtype(jnp.float32)}
    single, double = particles_after("numerics.dtype=float32"), particles_after()
    for name in ("x", "p"):
        ref = np.asarray(getattr(double, name))
        off_mixed = np.abs(np.asarray(getattr(mixed, name), float) - ref).max()
        off_single = np.abs(np.asarray(getattr(single, name), float) - ref).max()
        print(
            name,
            "largest difference from float64: mixed",
            off_mixed,
            "float32",
            off_single,
        )
        assert off_mixed < 0.3 * off_single  # measured 0.11 (x), 0.11 (p)


def test_float64_positions_are_refused_for_a_float64_run():
    with pytest.raises(config.ConfigError, match="numerics.positions"):
        small_column("numerics.positions=float64")
