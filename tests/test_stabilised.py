"""The stabilised scheme's terms (``numerics.scheme = "stabilised"``) and the
surface-integrated pressure force, each against an exact value: shifting
leaves a uniform lattice in place and parts a close pair, the density
diffusion vanishes on a hydrostatic field and conserves mass, without its
remedies the scheme is the paper's to round-off, its one-gather gradient
is (2), and a flat face in a uniform pressure carries
P l0^(d-1) per face particle."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _lattice import brute_idx, lattice

from emps_jax import build, config, fluid
from emps_jax.rollout import Simulation
from emps_jax.state import Particles, Tag

L0 = 0.01


def assembly(**static):
    """Static and Params of a small tank (host only), the Static set for
    arrays of any rows (no ordering) and no bodies, with ``static``'s changes."""
    cfg = config.from_dict(
        {
            "scene": {
                "tank": [0.3, 0.3],
                "fluid": [{"min": [0, 0], "max": [0.2, 0.2]}],
            },
            "numerics": {"l0": L0, "scheme": "stabilised"},
        }
    )
    asm = build.build(cfg)
    st = dataclasses.replace(
        asm.static,
        rows=None,
        body_rows=np.zeros(0, np.int32),
        body_of=np.zeros(0, np.int32),
        n_bodies=0,
        **static,
    )
    return st, asm.params


def particles(x, v=None, n=None, tag=None):
    x = jnp.asarray(x)
    count = x.shape[0]
    return Particles(
        x=x,
        v=jnp.zeros_like(x) if v is None else jnp.asarray(v),
        p=jnp.zeros(count),
        n=jnp.zeros(count) if n is None else jnp.asarray(n),
        tag=jnp.full(count, Tag.FLUID, jnp.int8) if tag is None else jnp.asarray(tag),
    )


def edge_distance(x, size):
    """Lattice steps from each site of an size^d lattice to its nearest edge."""
    k = np.rint(x / L0).astype(int)
    return np.min(np.minimum(k, size - 1 - k), axis=1)


def test_shifting_leaves_a_uniform_lattice_in_place():
    st, prm = assembly(shifting=True, diffusion=False)
    size = 14
    x = lattice(2, size, L0)
    v = np.tile([0.7, -0.3], (len(x), 1))
    pt = particles(x, v)
    idx = brute_idx(x, st.cutoff)
    grad_c = sums(st, prm, pt, idx)["shift"]
    moved = fluid.shifted(st, prm, pt.x, pt.v, grad_c, pt.tag)
    inside = edge_distance(x, size) >= 2  # full support: r_e = 2.1 l0
    assert inside.sum() > 50
    np.testing.assert_allclose(np.asarray(moved)[inside], x[inside], rtol=0, atol=1e-15)
    # the outermost sites are the free surface (div r < 1.5): never shifted
    edge = edge_distance(x, size) == 0
    np.testing.assert_array_equal(np.asarray(moved)[edge], x[edge])


def test_shifting_parts_a_close_pair():
    st, prm = assembly(shifting=True, diffusion=False)
    size = 14
    x = lattice(2, size, L0)
    a = int(np.argmin(np.sum((x - [6 * L0, 6 * L0]) ** 2, axis=1)))
    b = int(np.argmin(np.sum((x - [7 * L0, 6 * L0]) ** 2, axis=1)))
    x[a, 0] += 0.3 * L0  # a crowds b
    pt = particles(x, np.tile([1.0, 0.0], (len(x), 1)))
    grad_c = sums(st, prm, pt, brute_idx(x, st.cutoff))["shift"]
    moved = np.asarray(fluid.shifted(st, prm, pt.x, pt.v, grad_c, pt.tag))
    assert moved[b, 0] - moved[a, 0] > x[b, 0] - x[a, 0]
    assert moved[a, 0] < x[a, 0] and moved[b, 0] > x[b, 0]


def test_shifting_next_to_the_surface_is_nil_with_grad_c_as_its_normal():
    """The band next to the surface (div r between the threshold and the
    midpoint to d) keeps the part of grad C tangential to the normal
    -grad C / |grad C|: with the normal taken from grad C itself that part
    is nil, so these particles are not shifted either (the docstring of
    ``fluid.surface_treated`` says so); the bulk keeps grad C whole."""
    rng = np.random.default_rng(3)
    grad_c = jnp.asarray(rng.standard_normal((3, 2)) * 50.0)
    div_r = jnp.asarray([1.0, 1.6, 1.9])  # surface, band, bulk (2D, 1.5)
    out = np.asarray(fluid.surface_treated(grad_c, div_r, jnp.ones(3, bool), 1.5, 2))
    size = np.linalg.norm(np.asarray(grad_c), axis=1)
    assert np.all(out[0] == 0.0)
    assert np.linalg.norm(out[1]) <= 1e-14 * size[1]
    np.testing.assert_array_equal(out[2], np.asarray(grad_c)[2])


def hydrostatic_density(x, prm, height):
    """n of a still column: n0 (1 + g (H - z) / c^2), the linear (8)."""
    n0, c, g = float(prm.ref_density.n0), float(prm.c), -float(prm.gravity[-1])
    return n0 * (1.0 + g * (height - x[:, -1]) / c**2)


def sums(st, prm, pt, idx):
    """``fluid.stabilised_sums`` of particles pt (their n and its P)."""
    n0 = prm.ref_density.n0
    p = fluid.pressure(pt.n, n0, prm.rho0, prm.c, fluid.has_pressure(pt.tag))
    return fluid.stabilised_sums(st, prm, pt.x, pt.n, p, idx, pt.tag)


def diffused(st, prm, pt, idx):
    """dt D, the number density the diffusion adds in one step, (N,)."""
    return np.asarray(sums(st, prm, pt, idx)["diffused"])


def test_density_diffusion_vanishes_on_a_hydrostatic_field():
    st, prm = assembly(shifting=False, diffusion=True)
    x = lattice(2, 16, L0)
    pt = particles(x, n=hydrostatic_density(x, prm, 16 * L0))
    idx = brute_idx(x, st.cutoff)
    # exact pair by pair, the free surface and the lattice's sides included
    n0 = float(prm.ref_density.n0)
    assert np.abs(diffused(st, prm, pt, idx)).max() < 1e-14 * n0


def test_density_diffusion_conserves_mass_and_smooths():
    st, prm = assembly(shifting=False, diffusion=True)
    x = lattice(2, 16, L0)
    rng = np.random.default_rng(3)
    n0 = float(prm.ref_density.n0)
    n = n0 * (1.0 + 1e-3 * rng.standard_normal(len(x)))
    pt = particles(x, n=n)
    idx = brute_idx(x, st.cutoff)
    change = diffused(st, prm, pt, idx)
    assert np.abs(change).max() > 1e-6 * n0  # it acts
    assert abs(change.sum()) < 1e-12 * np.abs(change).sum()  # and moves n only
    # it damps the noise: the diffused field is closer to its mean
    assert np.std(n + change) < np.std(n)


def test_the_stabilised_pass_gives_the_papers_pressure_gradient():
    """Its <grad P> (2), each neighbour's P formed from its n, is the
    paper's pass over gathered P (a perturbed lattice, walls below)."""
    st, prm = assembly(shifting=True, diffusion=True)
    rng = np.random.default_rng(1)
    x = lattice(2, 12, L0) + 0.1 * L0 * rng.standard_normal((144, 2))
    tag = np.where(x[:, 1] < 2 * L0, Tag.WALL, Tag.FLUID).astype(np.int8)
    n0 = float(prm.ref_density.n0)
    n = n0 * (1.0 + 2e-3 * rng.standard_normal(144))
    pt = particles(x, n=n, tag=jnp.asarray(tag))
    idx = brute_idx(x, st.cutoff)
    p = fluid.pressure(pt.n, n0, prm.rho0, prm.c, fluid.has_pressure(pt.tag))
    assert np.count_nonzero(np.asarray(p)) > 40  # compressed and not
    expected = fluid.pressure_gradient(st, prm, pt.x, p, idx, pt.tag)
    got = sums(st, prm, pt, idx)["grad_p"]
    scale = float(jnp.abs(expected).max())
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * scale)


def test_without_its_remedies_the_stabilised_step_is_the_papers():
    """n = (9) + diffused, diffused = 0 without diffusion: with both remedies
    off the stabilised scheme takes the paper's steps to round-off (a dam
    break with a floating box, 30 steps, float64; its own gradient pass
    forms each P_j from n_j, so not bit for bit)."""
    sets = [
        "numerics.l0=0.02",
        "numerics.density_diffusion=0",
        "numerics.shifting=0",
        "time.settle=0",
    ]
    runs = {}
    for scheme in ("paper", "stabilised"):
        cfg = config.load("dam_break_body_2d", [*sets, f"numerics.scheme='{scheme}'"])
        sim = Simulation.from_config(cfg)
        nbr = sim.neighbours.allocate(sim.state.particles.x)
        pt = fluid.with_pressure(sim.static, sim.params, sim.state.particles, nbr)
        step = jax.jit(fluid.make_step(sim.static, sim.neighbours))
        state = sim.state.replace(particles=pt)
        for _ in range(30):
            state, nbr = step(sim.params, state, nbr)
        runs[scheme] = state
    paper, stabilised = runs["paper"], runs["stabilised"]
    assert np.abs(np.asarray(paper.particles.v)).max() > 1e-3  # it moved
    for field in ("x", "v", "p", "n"):
        a, b = getattr(stabilised.particles, field), getattr(paper.particles, field)
        scale = float(np.abs(np.asarray(b)).max())
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(stabilised.bodies.x, paper.bodies.x, rtol=1e-13)
    np.testing.assert_array_equal(stabilised.particles.diffused, 0.0)


def test_the_diffused_part_is_recovered_on_restart():
    """n - (9) at the frame's positions, for the fluid only."""
    st, prm = assembly(shifting=False, diffusion=True)
    x = lattice(2, 10, L0)
    tag = np.full(len(x), Tag.FLUID, np.int8)
    tag[:10] = Tag.WALL
    idx = brute_idx(x, st.cutoff)
    pt = particles(x, tag=jnp.asarray(tag))
    n9 = np.asarray(fluid.with_pressure(st, prm, pt, Neighbourless(idx)).n)
    n = n9 + np.linspace(-1e-3, 1e-3, len(x))
    got = fluid.with_diffused(st, prm, pt.replace(n=jnp.asarray(n)), Neighbourless(idx))
    expected = np.where(tag == Tag.FLUID, n - n9, 0.0)
    np.testing.assert_allclose(np.asarray(got.diffused), expected, rtol=0, atol=1e-15)


@dataclasses.dataclass
class Neighbourless:
    """What ``fluid.with_pressure`` reads of a neighbour list: idx."""

    idx: object


@pytest.mark.parametrize("dim", [2, 3])
def test_a_flat_face_in_uniform_pressure_carries_p_per_face_particle(dim):
    """A body 3 layers deep and ``width`` columns wide in a wall of the
    same lattice, under fluid at a uniform P: F = -P l0^(d-1) per face
    particle, normal to the face, exactly (``kernels.surface_sum``)."""
    span, width = (12, 4) if dim == 2 else (8, 3)
    grid = lattice(dim, span, L0) - L0 * (span // 2)
    grid[:, -1] += L0 * (span // 2) - 3 * L0  # z from -3 l0 up
    solid = grid[:, -1] < 0
    body = solid & np.all(np.abs(grid[:, :-1]) < (width / 2) * L0, axis=1)
    tag = np.where(solid, Tag.WALL, Tag.FLUID).astype(np.int8)
    tag[body] = Tag.RIGID
    st, _ = assembly()
    st = dataclasses.replace(
        st,
        dim=dim,
        body_rows=np.nonzero(body)[0].astype(np.int32),
        body_of=np.zeros(body.sum(), np.int32),
        n_bodies=1,
    )
    p = np.where(tag == Tag.FLUID, 250.0, 0.0)
    force = np.asarray(
        fluid.surface_pressure_force(
            st, jnp.asarray(grid), jnp.asarray(p), brute_idx(grid, st.cutoff), tag
        )
    )
    faces = width ** (dim - 1)
    expected = np.zeros(3)
    expected[dim - 1] = -250.0 * L0 ** (dim - 1) * faces
    np.testing.assert_allclose(force[0], expected, rtol=1e-12, atol=1e-12)
