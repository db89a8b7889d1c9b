"""Design studies (``emps_jax.design``): the geometry map, the objectives and
gradients of a short held-deck rollout against central finite differences."""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import bearings, bridge, config
from emps_jax import design as D

# The small bridge_section_2d variant of experiments/design/common.py.
SETS = [
    *bridge.DESIGN_VARIANT,
    "numerics.collision_distance=0",
    "time.save_dt=0.005",
    "output.plot=false",
]
T_START = 0.15  # s: the bore front is 1.2 l0 from the deck
STEPS, CHUNK = 200, 25
H = 1e-6  # m, central-difference step: the landscape is rough on 1e-5 m
OBJ = D.Objective(temperature=0.2)  # smooth peak at 0.2 W


def section(*extra):
    return config.load("bridge_section_2d", [*SETS, *extra])


def scene_of(cfg):
    """The host particles of a bridge case (``bridge.scene_of``)."""
    return bridge.scene_of(cfg)[1]


def numpy_mass_properties(x, mass, l0):
    """Reference in NumPy of a 2D body's (mass, com (3,), inertia (3, 3)):
    point masses plus each particle's own m l0^2 / 6 about every axis, the
    z-x and z-y products zeroed (a planar body rotates about z only)."""
    x3 = np.zeros((len(x), 3))
    x3[:, :2] = x
    total = float(mass.sum())
    com = (mass[:, None] * x3).sum(0) / total
    r = x3 - com
    inertia = np.einsum("m,mk,ij->ij", mass, r * r, np.eye(3)) - np.einsum(
        "m,mi,mj->ij", mass, r, r
    )
    inertia += np.eye(3) * total * l0 * l0 / 6.0
    inertia[2, :2] = inertia[:2, 2] = 0.0
    return total, com, inertia


@pytest.fixture(scope="module")
def family_case():
    """The variant's lattice design at t = 0 (no stepping)."""
    return D.prepare(section(), 0.0)


@pytest.fixture(scope="module")
def impact_case():
    """The variant pre-run to T_START (deck held at the lattice design)."""
    t0 = time.perf_counter()
    case = D.prepare(section(), T_START)
    print(f"\npre-run to t = {T_START} s: {time.perf_counter() - t0:.1f} s")
    return case


def test_geometry_map_reproduces_the_lattice_design(family_case):
    fam = family_case.family
    sp = scene_of(family_case.cfg)
    deck = sp.x[sp.body == fam.body]
    x = np.asarray(fam.positions(family_case.default))
    print("deck particles", len(x), "default", family_case.default.as_dict())
    np.testing.assert_array_equal(x, deck)
    assert family_case.default.girder_depth == pytest.approx(0.032)  # 4 layers
    # where the lattice can express a design with the same particles, the map
    # puts them where scene.build does: the soffit one layer higher
    l0 = fam.l0
    up = section(f"bridge.clearance={fam.default.clearance + l0}")
    sp_up = scene_of(up)
    moved = sp_up.x[sp_up.body == fam.body]
    mapped = fam.positions(family_case.default.replace(clearance=0.04 + l0))
    np.testing.assert_allclose(np.asarray(mapped), moved, atol=1e-12)
    # one more web layer: slab and flange where scene.build puts them
    deep = section(f"bridge.girder_depth={fam.default.girder_depth + l0}")
    sp_deep = scene_of(deep)
    x_deep = sp_deep.x[sp_deep.body == fam.body]
    mapped = np.asarray(
        fam.positions(family_case.default.replace(girder_depth=0.032 + l0))
    )
    for part, z_cut in ((D.SLAB, fam.z_slab + l0), (D.FLANGE, fam.z_flange)):
        mine = mapped[fam.part == part]
        theirs = x_deep[
            (x_deep[:, 1] > z_cut) if part == D.SLAB else (x_deep[:, 1] < z_cut)
        ]
        np.testing.assert_allclose(
            mine[np.lexsort(mine.T)], theirs[np.lexsort(theirs.T)], atol=1e-12
        )
    web = mapped[fam.part == D.WEB]
    assert web[:, 1].max() < fam.z_slab + l0 and web[:, 1].min() > fam.z_flange


def test_geometry_map_is_smooth_and_mass_properties_match_numpy(family_case):
    fam, d0 = family_case.family, family_case.default
    d1 = d0.replace(girder_depth=0.035, clearance=0.043, overhang=0.018)
    jac = jax.jacfwd(fam.positions)
    j0, j1 = jac(d0), jac(d1)
    for k in D.FIELDS:  # affine at zero slope: the same Jacobian everywhere
        if k != "cross_slope":  # (its lever arm moves with the overhang)
            np.testing.assert_allclose(getattr(j0, k), getattr(j1, k), atol=1e-12)
    assert np.all(np.isfinite(np.asarray(j0.girder_depth)))
    # the slab rides on the webs; the flange does not stretch
    dz = np.asarray(j0.girder_depth)[:, 1]
    assert np.all(dz[fam.part == D.SLAB] == 1.0)
    assert np.all(dz[fam.part == D.FLANGE] == 0.0)
    assert np.all((dz[fam.part == D.WEB] > 0) & (dz[fam.part == D.WEB] < 1))
    x1 = np.asarray(fam.positions(d1))
    total, com, inertia = fam.mass_properties(d1)
    t_np, c_np, i_np = numpy_mass_properties(x1, fam.mass, fam.l0)
    print("mass", float(total), "com", np.asarray(com), "I_zz", float(inertia[2, 2]))
    assert float(total) == pytest.approx(t_np, rel=1e-14)
    np.testing.assert_allclose(np.asarray(com), c_np, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(inertia), i_np, rtol=1e-12, atol=1e-18)
    # apply(): bodies and offsets as build.build makes them
    prm0, st0 = family_case.params, family_case.state
    prm, st = fam.apply(d0, prm0, st0)
    k = fam.body
    np.testing.assert_allclose(
        np.asarray(st.bodies.x), np.asarray(st0.bodies.x), atol=1e-13
    )
    np.testing.assert_allclose(
        np.asarray(prm.bodies.inertia),
        np.asarray(prm0.bodies.inertia),
        rtol=1e-12,
        atol=1e-16,
    )
    np.testing.assert_allclose(
        np.asarray(prm.bodies.offset), np.asarray(prm0.bodies.offset), atol=1e-13
    )
    prm, st = fam.apply(d1, prm0, st0)
    assert bool(st.bearings.held[k]) and np.isinf(float(prm.bearings.capacity[k]))
    rows = np.asarray(family_case.static.body_rows)[fam.rows]
    np.testing.assert_array_equal(rows, fam.particle_rows)
    np.testing.assert_allclose(np.asarray(st.particles.x)[rows], x1, atol=1e-15)


def test_cross_slope_tilts_the_slab_and_hangs_the_girders_under_it(family_case):
    fam, d0 = family_case.family, family_case.default
    s = 0.04
    x0 = np.asarray(fam.positions(d0))
    x1 = np.asarray(fam.positions(d0.replace(cross_slope=s, overhang=0.024)))
    slab = fam.part == D.SLAB
    np.testing.assert_array_equal(x1[slab, 0], x0[slab, 0])
    # the slab is a straight line of slope -s through the road level at the
    # centre line, the offshore (low x) edge the higher
    coef = np.polyfit(x1[slab, 0], x1[slab, 1], 1)
    assert coef[0] == pytest.approx(-s, rel=1e-12)
    assert np.polyval(coef, fam.x_centre) == pytest.approx(x0[slab, 1][0], abs=1e-14)
    # each girder moves rigidly and vertically, by the slab's rise at its web
    for k in range(fam.n_girders):
        web = (fam.girder == k) & (fam.part == D.WEB)
        dz = (
            x1[fam.girder == k, 1]
            - np.asarray(fam.positions(d0.replace(overhang=0.024)))[fam.girder == k, 1]
        )
        np.testing.assert_allclose(dz, dz[0], atol=1e-15)
        assert dz[0] == pytest.approx(s * (fam.x_centre - x1[web, 0].mean()), rel=1e-12)
    assert fam.x_centre == pytest.approx(0.54, abs=1e-15)  # 0.448..0.632 m
    webs = [fam.x0[(fam.girder == k) & (fam.part == D.WEB), 0][0] for k in range(4)]
    assert fam.spacing(d0) == pytest.approx(np.diff(webs).min(), abs=1e-15)
    assert fam.spacing(d0.replace(overhang=0.024)) == pytest.approx(
        np.diff(webs).min() - 2 * 0.004 / 3, abs=1e-15
    )


def test_designs_outside_the_family_are_refused_by_name(family_case):
    fam, d0 = family_case.family, family_case.default
    assert fam.check(d0) is d0
    lo, hi = fam.bounds()["girder_depth"]
    assert lo < float(d0.girder_depth) < hi
    for key, value in (
        ("girder_depth", lo - 1e-3),
        ("girder_depth", hi + 1e-3),
        ("overhang", 0.5 * fam.width),  # the outer girders meet the inner ones
        ("cross_slope", -0.12),
        ("clearance", -fam.still_water),  # the soffit on the bed
        ("fairing_run", 0.2),  # this lattice design has no fairing
    ):
        with pytest.raises(ValueError, match=f"design {key} = .* outside"):
            fam.check(d0.replace(**{key: value}))
    # a slope lowers the onshore girder below the nominal soffit: a clearance
    # the box accepts (2.5 l0 above the bed) is refused at 10 %, which drops
    # the outer girder by 0.1 x 0.07 m, 0.9 l0
    l0 = fam.l0
    low = d0.replace(clearance=2.5 * l0 - fam.still_water)
    assert fam.check(low) is low
    with pytest.raises(ValueError, match="cross_slope = 0.1 .* above the bed"):
        fam.check(low.replace(cross_slope=0.1))
    assert fam.check(low.replace(cross_slope=0.02)) is not None  # drops 0.18 l0
    wild = d0.replace(girder_depth=1.0, overhang=-1.0, cross_slope=0.5)
    fam.check(jax.tree.map(float, fam.project(wild)))
    assert jax.tree.map(float, fam.project(d0)) == jax.tree.map(float, d0)


def test_fairing_slides_along_its_plate_and_stretches_with_the_girder():
    cfg = section("bridge.fairing=true", "bridge.fairing_run=0.25")
    case = D.prepare(cfg, 0.0)
    fam, d0 = case.family, case.default
    sp = scene_of(cfg)
    np.testing.assert_array_equal(
        np.asarray(fam.positions(d0)), sp.x[sp.body == fam.body]
    )
    plate = fam.part == D.FAIRING
    assert fam.has_fairing and plate.sum() == 4  # one per layer below the slab
    assert float(d0.fairing_run) == 0.25
    x0 = np.asarray(fam.positions(d0))
    # a flatter plate: each particle slides along its layer by its depth
    # below the slab times the change of run
    x1 = np.asarray(fam.positions(d0.replace(fairing_run=0.4)))
    below = fam.z_slab - x0[plate, 1]
    np.testing.assert_allclose(x1[plate, 0] - x0[plate, 0], 0.15 * below, atol=1e-15)
    np.testing.assert_array_equal(x1[~plate], x0[~plate])
    # a deeper girder at the same run: the plate keeps its fractions of the
    # depth below the slab, and its foot moves out with the depth
    deep = d0.replace(girder_depth=0.04)
    x2 = np.asarray(fam.positions(deep))
    slab_z = x2[fam.part == D.SLAB, 1][0] - 0.5 * fam.l0  # its underside
    np.testing.assert_allclose(
        (slab_z - x2[plate, 1]) / 0.04, (fam.z_slab - x0[plate, 1]) / 0.032, atol=1e-13
    )
    np.testing.assert_allclose(
        x2[plate, 0] - x0[plate, 0], 0.25 * (0.04 / 0.032 - 1) * below, atol=1e-15
    )
    # the fairing hangs from the slab's edge, not from the girders
    x3 = np.asarray(fam.positions(d0.replace(overhang=0.024)))
    np.testing.assert_array_equal(x3[plate], x0[plate])
    fam.check(d0.replace(fairing_run=0.3))
    with pytest.raises(ValueError, match="fairing's particles 1.5.* l0 apart"):
        fam.check(d0.replace(fairing_run=0.4))
    # the nominal projection (foot at the flange's face) spreads the snapped
    # particles past 1.5 l0: check still refuses it
    with pytest.raises(ValueError, match="fairing's particles 1.6 l0 apart"):
        fam.check(jax.tree.map(float, fam.project(d0.replace(fairing_run=0.8))))
    # the first girder moved 5 mm towards the edge, onto the fairing's foot
    with pytest.raises(ValueError, match="fairing particle 0.375 l0 from a girder"):
        fam.check(d0.replace(overhang=0.015))
    with pytest.raises(ValueError, match=r"fairing_run = -0.1 is outside .*\[0, 1\]"):
        fam.check(d0.replace(fairing_run=-0.1))
    with pytest.raises(config.ConfigError, match="bridge.fairing_run = 0.9"):
        bridge.validate(section("bridge.fairing=true", "bridge.fairing_run=0.9"))


def test_a_fairing_on_a_girder_cell_is_refused_and_one_beside_it_is_whole():
    # a wide flange's wing reaches under the fairing's foot: the two would be
    # one particle, and the plate would lack its foot
    with pytest.raises(
        config.ConfigError,
        match="fairing's particle 1 above the soffit on girder 1's flange",
    ):
        bridge.validate(
            section(
                "bridge.fairing=true",
                "bridge.fairing_run=0.22",
                "bridge.flange_width=0.024",
            )
        )
    # within the nominal reach (foot 15.8 mm in, flange face at 16 mm) but
    # snapped onto the flange's cell
    with pytest.raises(config.ConfigError, match="on girder 1's flange"):
        bridge.validate(section("bridge.fairing=true", "bridge.fairing_run=0.45"))
    # beside the wide flange: a whole plate, one particle per layer, and the
    # web told from it by its own box
    cfg = section(
        "bridge.fairing=true", "bridge.fairing_run=0.1", "bridge.flange_width=0.024"
    )
    fam = D.prepare(cfg, 0.0).family
    web = (fam.girder == 0) & (fam.part == D.WEB)
    np.testing.assert_array_equal(fam.x0[web, 0], 0.468)  # the web's column only
    assert fam.anchor[fam.girder == 0][0] == pytest.approx(0.468, abs=1e-15)
    plate = fam.x0[fam.part == D.FAIRING]
    assert len(plate) == 4  # one per layer from the soffit to the slab
    np.testing.assert_allclose(plate[:, 0], 0.452)


def test_objectives_bound_the_peak_and_filter_as_the_bearings_do():
    rng = np.random.default_rng(0)
    f = jnp.asarray(rng.normal(size=500) * 5.0 - 40.0)
    for temp in (0.05, 0.5, 5.0):
        s = float(D.smooth_max(f, temp))
        print(f"T = {temp}: smooth {s:.4f}, max {float(f.max()):.4f}")
        assert float(f.max()) - temp * np.log(500) <= s <= float(f.max())
    assert float(D.smooth_max(jnp.full(7, 3.0), 0.1)) == pytest.approx(3.0)
    assert float(D.smooth_max(f, 1e-3)) == pytest.approx(float(f.max()), abs=1e-2)
    force = jnp.asarray(rng.normal(size=(30, 3)))
    start = jnp.asarray([0.0, -39.24, 0.0])
    mine = D.low_pass(force, 0.3, start)
    b = bearings.Bearings.create([True], load=start[None])
    prm = bearings.BearingParams(
        capacity=jnp.asarray([jnp.inf]),
        shear_capacity=jnp.asarray([jnp.inf]),
        alpha=jnp.asarray(0.3),
    )
    for k in range(30):
        b = bearings.update(b, prm, force[k][None], jnp.asarray(k), 2)
        np.testing.assert_allclose(
            np.asarray(mine[k]), np.asarray(b.load[0]), rtol=1e-12, atol=1e-15
        )
    with pytest.raises(ValueError, match="multiple"):
        D.Setup(None, None, None, 100, 30)


def test_impulse_and_quasi_steady_uplift_of_a_made_up_history():
    """A push of 10 N/m for the first 40 of 100 steps (dt = 1 ms) on a
    deck of weight 39.24 N/m, then 2 N/m: impulse 0.4 + 0.12 N s/m, the
    quasi-steady uplift (last quarter) 2 - 39.24 N/m."""
    w, dt = 39.24, 1e-3
    push = np.where(np.arange(100) < 40, 10.0, 2.0)
    force = np.zeros((100, 3))
    force[:, 1] = push - w
    trace = D.Trace(
        force=jnp.asarray(force),
        error=jnp.asarray(0),
        overflow=jnp.asarray(False),
        weight=jnp.asarray(w),
        start_load=jnp.asarray([0.0, -w, 0.0]),
        dt=jnp.asarray(dt),
    )
    out = D.objectives(trace, D.Objective(), w)
    assert float(out["uplift_impulse"]) == pytest.approx(0.52, rel=1e-12)
    assert float(out["quasi_steady_uplift"]) == pytest.approx(2.0 - w, rel=1e-12)
    half = D.objectives(trace, D.Objective(quasi_steady=0.7), w)
    assert float(half["quasi_steady_uplift"]) == pytest.approx(
        (10 * 10 + 60 * 2) / 70 - w, rel=1e-12
    )
    with pytest.raises(ValueError, match="quasi_steady"):
        D.Objective(quasi_steady=0.0)


def _fd(fwd, case, name, h):
    d0 = case.default
    plus = d0.replace(**{name: getattr(d0, name) + h})
    minus = d0.replace(**{name: getattr(d0, name) - h})
    return (float(fwd(plus, *case.start)[0]) - float(fwd(minus, *case.start)[0])) / (
        2 * h
    )


@pytest.fixture(scope="module")
def gradient(impact_case):
    """(setup, value, aux, grad) of the smooth peak over STEPS steps."""
    case = impact_case
    setup = D.Setup.of(case, STEPS, CHUNK)
    t0 = time.perf_counter()
    (value, aux), grad = D.value_and_grad(setup, OBJ)(case.default, *case.start)
    print(
        f"\nvalue_and_grad ({STEPS} steps, compile + run): {time.perf_counter() - t0:.1f} s"
    )
    return setup, value, aux, grad


def test_gradient_matches_central_differences(impact_case, gradient):
    case = impact_case
    gap = case.family.fluid_gap(case.default, case.state)
    print(f"\nfluid gap at the start {gap:.2f} l0")
    assert gap > 1.0
    setup, value, aux, grad = gradient
    assert not bool(aux["overflow"]) and int(aux["error"]) == 0
    print(
        f"smooth peak {float(value):.4f} N/m, hard peak {float(aux['peak_uplift']):.4f}, "
        f"peak horizontal {float(aux['peak_horizontal']):.3f}"
    )
    leaves = jax.tree.leaves(grad)
    assert all(np.isfinite(float(g)) for g in leaves)
    fwd = D.forward(setup, OBJ)
    for name in ("girder_depth", "clearance", "cross_slope"):
        ad = float(getattr(grad, name))
        fd = _fd(fwd, case, name, H)
        rel = abs(fd - ad) / abs(ad)
        print(
            f"d/d {name}: AD {ad:.6g}, central FD (h = {H:g}) {fd:.6g}, rel. error {rel:.2e}"
        )
        # N/m per m (per unit slope): the deck is loaded by the bore
        assert abs(ad) > (0.01 if name == "cross_slope" else 1.0)
        assert rel < 0.02
    # the girders are wetted: the web stretch is not a mere shift of the deck
    gd, gc = float(grad.girder_depth), float(grad.clearance)
    assert abs(gd - gc) > 0.01 * abs(gc)


def test_jvp_equals_vjp_contraction(impact_case, gradient):
    case = impact_case
    setup, value, _, grad = gradient
    u = D.Design(
        girder_depth=jnp.asarray(0.6),
        clearance=jnp.asarray(-0.3),
        overhang=jnp.asarray(0.2),
        cross_slope=jnp.asarray(0.5),
    )
    t0 = time.perf_counter()
    v_jvp, tangent = D.directional(setup, OBJ)(case.default, u, *case.start)
    contraction = sum(float(getattr(grad, k)) * float(getattr(u, k)) for k in D.FIELDS)
    print(
        f"\njvp {float(tangent):.12g}, vjp . u {contraction:.12g} "
        f"(jvp compile + run {time.perf_counter() - t0:.1f} s)"
    )
    assert abs(contraction) > 1.0
    assert float(v_jvp) == pytest.approx(float(value), rel=1e-13)
    assert float(tangent) == pytest.approx(contraction, rel=1e-9)


def test_checkpointing_changes_nothing(impact_case):
    case = impact_case
    short = D.Setup.of(case, 50, CHUNK, "step")
    (v1, _), g1 = D.value_and_grad(short, OBJ)(case.default, *case.start)
    plain = dataclasses.replace(short, remat="none")
    (v2, _), g2 = D.value_and_grad(plain, OBJ)(case.default, *case.start)
    print(f"\nremat step: {float(g1.clearance):.12g}, none: {float(g2.clearance):.12g}")
    assert float(v2) == pytest.approx(float(v1), rel=1e-13)
    for k in D.FIELDS:
        assert float(getattr(g2, k)) == pytest.approx(
            float(getattr(g1, k)), rel=1e-9, abs=1e-12
        )
    # truncation cuts the fluid's memory of the design, not the values
    cut = dataclasses.replace(short, truncate=10)
    (v3, _), g3 = D.value_and_grad(cut, OBJ)(case.default, *case.start)
    print(f"cut every 10 steps: {float(g3.clearance):.12g}")
    assert float(v3) == float(v1)
    assert abs(float(g3.clearance) / float(g1.clearance) - 1) > 1e-6
    with pytest.raises(ValueError, match="truncate must be >= 0"):
        dataclasses.replace(short, truncate=-1)
    # the pair sums' gathering adjoints: the same value, the same gradient
    gathered = dataclasses.replace(short, adjoint="gather")
    (v4, _), g4 = D.value_and_grad(gathered, OBJ)(case.default, *case.start)
    print(f"gathering adjoint: {float(g4.clearance):.12g}")
    assert float(v4) == float(v1)
    for k in D.FIELDS:
        assert float(getattr(g4, k)) == pytest.approx(
            float(getattr(g1, k)), rel=1e-9, abs=1e-12
        )
    with pytest.raises(ValueError, match="adjoint must be 'autodiff' or 'gather'"):
        dataclasses.replace(short, adjoint="scatter")
    with pytest.raises(ValueError, match="forward mode .* adjoint='autodiff'"):
        D.directional(gathered, OBJ)
