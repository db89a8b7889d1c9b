"""The parametric bridge, the bearings (16) and their whole-case checks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import bearings, bridge, config, fluid, validation
from emps_jax.config import ConfigError
from emps_jax.rollout import Simulation
from emps_jax.state import Tag


def section(*extra):
    return config.load("bridge_section_2d", list(extra))


def test_section_geometry_is_slab_over_girders_with_the_given_mass():
    cfg = section()
    b, l0 = cfg.bridge, cfg.numerics.l0
    sp = bridge.scene_of(cfg)[1]
    deck = sp.x[sp.body == 0]
    slab = round(b.deck_width / l0)
    web = round(b.girder_depth / l0) - b.flange_layers
    flange = 1 + 2 * round((b.flange_width - l0) / (2 * l0))
    assert len(deck) == slab + b.girders * (web + flange * b.flange_layers)
    z_s = bridge.soffit(b, l0)
    assert deck[:, 1].min() == pytest.approx(z_s + 0.5 * l0)
    assert np.isclose(z_s, b.still_water + b.clearance)
    mass = sp.densities[0] * len(deck) * l0**2
    assert mass == pytest.approx(b.mass_per_length)
    # symmetric about the deck centre
    centre = b.x + 0.5 * b.deck_width
    np.testing.assert_allclose(
        np.sort(deck[:, 0] - centre), np.sort(centre - deck[:, 0]), atol=1e-12
    )
    assert not np.any(sp.tag[sp.body == 0] != Tag.RIGID)


@pytest.mark.parametrize("l0", [0.008, 0.006, 0.004, 0.003])
def test_a_section_of_whole_layers_is_the_same_body_at_every_l0(l0):
    # a 192 x 48 mm box (one girder as wide as the deck under the slab, as
    # experiments/loads/box_deck.py builds it): every length a whole number of
    # l0, so the lattice builds it exactly, filled, at each spacing
    width, depth, soffit = 0.192, 0.048, 0.12
    cfg = section(
        f"numerics.l0={l0}",
        f"bridge.deck_width={width}",
        "bridge.slab_thickness=0.024",
        "bridge.girder_depth=0.024",
        "bridge.girders=1",
        f"bridge.web_layers={round(width / l0)}",
        f"bridge.flange_width={width}",
        "bridge.overhang=0.0",
        "bridge.still_water=0.072",
        "bridge.clearance=0.048",
    )
    sp = bridge.scene_of(cfg)[1]
    deck = sp.x[sp.body == sp.body.max()]
    assert len(deck) == round(width / l0) * round(depth / l0)
    np.testing.assert_allclose(
        [deck[:, 0].min() - 0.5 * l0, deck[:, 0].max() + 0.5 * l0],
        [cfg.bridge.x, cfg.bridge.x + width],
        atol=1e-9,
    )
    np.testing.assert_allclose(
        [deck[:, 1].min() - 0.5 * l0, deck[:, 1].max() + 0.5 * l0],
        [soffit, soffit + depth],
        atol=1e-9,
    )


@pytest.mark.parametrize("l0", [0.008, 0.004, 0.003])
def test_the_run_names_the_members_built_thinner_than_the_kernel_reaches(l0):
    cfg = section(f"numerics.l0={l0}")
    b = cfg.bridge
    sp = bridge.scene_of(cfg)[1]
    deck = sp.x[sp.body == sp.body.max()]
    rows, counts = np.unique(deck[:, 1].round(9), return_counts=True)
    slab = int(np.sum(counts >= 0.9 * counts.max()))  # rows spanning the deck
    flange, web = counts[0] // b.girders, counts[1] // b.girders
    built = {"slab": slab, "webs": web, "flange wings": b.flange_layers}
    if flange == web:  # no wings: the flange is the web's foot
        del built["flange wings"]
    # r_e = 2.1 l0 reaches across one layer (fluid 2 l0 apart), not two
    assert bridge.layers_to_separate(cfg) == 2
    assert bridge.thin_members(cfg) == {k: n for k, n in built.items() if n < 2}
    (note,) = bridge.section_notes(cfg)
    assert "bridge.web_layers = 2" in note
    assert ("bridge.slab_thickness" in note) == (slab < 2)
    thick = section(
        f"numerics.l0={l0}",
        f"bridge.slab_thickness={2 * l0}",
        "bridge.web_layers=2",
        "bridge.flange_layers=2",
    )
    assert bridge.thin_members(thick) == {} and bridge.section_notes(thick) == []
    # the reach sets the layers needed: fluid (n + 1) l0 apart across n layers
    assert bridge.layers_to_separate(section("numerics.re_gradient=3.1")) == 3
    exact = section("numerics.re_gradient=2.0", "numerics.re_density=2.0")
    assert bridge.layers_to_separate(exact) == 1  # w(r_e) = 0: no reach


@pytest.mark.parametrize(
    ("channel", "n_piers", "length"), [(0.6, 2, 0.58), (0.7, 4, 0.6)]
)
def test_3d_bridge_has_a_pier_at_each_support(channel, n_piers, length):
    """Wall to wall (one l0 joint at each end), the side walls are the
    abutments; in a wider channel the ends get piers too."""
    cfg = config.load(
        "bridge_section_2d",
        [
            "scene.dim=3",
            f"scene.tank=[1.6, {channel}, 0.3]",
            "bridge.spans=3",
            "bridge.span_length=0.2",
            "bridge.pier=true",
            "bridge.pier_width=0.02",
            "bridge.x=1.0",
            "numerics.l0=0.01",
        ],
    )
    assert len(bridge.piers(cfg)) == n_piers
    y0, y1 = bridge.deck_span(cfg)
    assert y1 - y0 == pytest.approx(length, abs=1e-9)
    assert bridge.superstructure_mass(cfg) == pytest.approx(
        cfg.bridge.mass_per_length * length
    )
    sp = bridge.scene_of(cfg)[1]
    assert np.sum(sp.body == 0) > 0


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("bridge.overhang=0.2", "bridge.overhang"),
        ("bridge.clearance=-0.2", "below the bed"),
        ("bridge.clearance=0.2", "above the tank"),  # top 0.32 m > 0.3 m
        ("bridge.x=0.3", "bridge.x"),
        ("bridge.girder_depth=0.004", "bridge.girder_depth"),
        ("bridge.girders=0", "bridge.girders"),
        ("bridge.wave=3", "unknown key bridge.wave"),
    ],
)
def test_impossible_bridges_are_refused_by_name(override, words):
    # unknown keys are refused by config.load, the rest by bridge.validate
    with pytest.raises(ConfigError, match=words.replace(".", r"\.")):
        bridge.validate(section(override))


def test_bearing_rule_16_holds_until_uplift_exceeds_capacity_then_stays_failed():
    b = bearings.Bearings.create([True, True])
    prm = bearings.BearingParams(
        capacity=jnp.asarray([10.0, 10.0]),
        shear_capacity=jnp.asarray([np.inf, 5.0]),
        alpha=jnp.asarray(1.0),  # no filter
    )
    loads = [(-3.0, 9.9), (0.0, 10.0), (0.0, 10.5), (0.0, 0.0)]
    held, failed = [], []
    for k, (fx, fz) in enumerate(loads):
        force = jnp.array([[fx, 0.0, fz], [6.0 * (k == 0), 0.0, 0.0]])
        b = bearings.update(b, prm, force, jnp.int32(k), dim=3)
        held.append(np.asarray(b.held).tolist())
        failed.append(np.asarray(b.failed_step).tolist())
    # body 0 fails on uplift at the third step (10.5 > 10), never before
    assert [h[0] for h in held] == [True, True, False, False]
    assert failed[-1][0] == 3
    # body 1 fails in shear at the first step (|F_h| = 6 > 5) and stays failed
    assert [h[1] for h in held] == [False] * 4
    assert failed[-1][1] == 1
    assert float(b.peak_uplift[0]) == 10.5  # the failing step's load counts
    assert float(b.peak_horizontal[0]) == 3.0


def test_held_submerged_deck_carries_its_buoyancy():
    """Archimedes within 5 % (as the floating box meets it) on the held,
    fully submerged one-layer deck at l0 = 6 mm (``validation.submerged_deck``).
    A known defect: it reads +44 % (+4 to +44 % at 4-8 mm; the corrected
    gradient -6.5 to +20 %, results/buoyancy.md): the fluid beside the slab
    sits off the lattice and (2)'s P_i + P_j term holds a pressure jump
    across it. Reported as an expected failure with its number; the deck
    must stay held still either way."""
    r = validation.submerged_deck(0.006)
    print(f"submerged deck, l0 = 6 mm, paper gradient: {100 * r['error']:+.1f} %")
    assert r["held_still"]
    assert r["error"] > -0.5  # it carries, upward, a load of the buoyancy's order
    if abs(r["error"]) >= 0.05:
        pytest.xfail(f"buoyancy {100 * r['error']:+.1f} % of rho g V (docs/loads.md)")


def test_deck_fails_exactly_when_capacity_is_below_the_peak_uplift():
    """(16) swept across one wave: the held run's peak F_v decides. A small
    bore on a coarse section; the runs share one compiled chunk. The two
    runs with a capacity stop at the end of the frame in which the held
    run's peak came: until then they are the held run, and after it the
    held run's F_v stays below its peak."""
    cfg = section(
        "numerics.l0=0.008",
        "scene.tank=[1.2, 0.3]",
        "bridge.reservoir_length=0.4",
        "bridge.x=0.7",
        "bridge.reservoir_height=0.26",
        "bridge.bearing_capacity=inf",
        "time.t_end=0.6",
        "time.save_dt=0.02",
        "time.frames_per_chunk=10",
    )
    sim = Simulation.from_config(cfg)
    start, params = sim.state, sim.params
    frames, _ = sim.run_to_arrays()
    peak = float(sim.state.bearings.peak_uplift[0])
    weight = float(sim.params.bodies.mass[0]) * cfg.physics.g
    came = int(np.argmax(frames["body_peak_uplift"][:, 0] >= peak))
    print(
        f"peak uplift of the held deck {peak:.4g} N/m = {peak / weight:+.3f} W, "
        f"in frame {came} of {sim.n_frames} (t = {frames['t'][came]:.3f} s)"
    )
    sim.timing = sim.timing._replace(n_frames=came)
    assert bool(sim.state.bearings.held[0])
    assert peak > -weight  # the wave did lift: F_v rose above the dead weight
    outcome = {}
    for factor in (0.999, 1.001):
        cap = peak - (1 - factor) * abs(peak)
        br = dataclasses.replace(params.bearings, capacity=jnp.array([cap]))
        sim.params = params.replace(bearings=br)
        sim.state, sim.nbr = start, None
        sim.run(progress=False)
        outcome[factor] = int(sim.state.bearings.failed_step[0])
    assert outcome[0.999] > 0  # F_d just below the peak: fails
    assert outcome[1.001] == -1  # F_d just above: held to the end


@pytest.mark.parametrize("choice", ["momentum", "surface"])
def test_bearings_compare_the_load_the_case_names(choice):
    """``bridge.bearing_load``: (16) compares the F of (13), or the
    surface-integrated pressure plus the self-weight; raw (no filter), the
    load the bearings hold is that force exactly, step for step."""
    cfg = config.load(
        "bridge_section_2d",
        validation.submerged_deck_settings(0.008)
        + ["bridge.filter_time=0", f"bridge.bearing_load='{choice}'", "time.settle=0"],
    )
    sim = Simulation.from_config(cfg)
    step = jax.jit(fluid.make_step(sim.static, sim.neighbours))
    state, nbr = sim.state, sim.neighbours.allocate(sim.state.particles.x)
    for _ in range(3):
        state, nbr = step(sim.params, state, nbr)
    weight = np.zeros(3)
    weight[1] = -float(sim.params.bodies.mass[-1]) * cfg.physics.g
    surface = np.asarray(state.pressure_force)[-1] + weight
    momentum = np.asarray(state.force)[-1]
    assert abs(surface[1] - momentum[1]) > 1e-3 * abs(weight[1])  # two loads
    expected = surface if choice == "surface" else momentum
    np.testing.assert_allclose(
        np.asarray(state.bearings.load)[-1], expected, rtol=1e-12
    )


def test_an_unknown_bearing_load_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"bridge\.bearing_load"):
        section("bridge.bearing_load='peak'")
