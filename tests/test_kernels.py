import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _lattice import brute_idx, lattice

from emps_jax import kernels
from emps_jax.state import Tag


def test_reference_values_2d_by_hand():
    # re = 2.1 l0 on a square lattice: 4 neighbours at l0, 4 at sqrt2 l0, 4 at 2 l0.
    re = 2.1
    rs = [1.0] * 4 + [math.sqrt(2)] * 4 + [2.0] * 4
    w = [re / r + r / re - 2 for r in rs]
    wg = [re / r - r / re for r in rs]
    ref = kernels.lattice_reference(2, 1.0, re)
    assert ref.n0 == pytest.approx(sum(w), rel=1e-14)
    assert ref.n0_grad == pytest.approx(sum(wg), rel=1e-14)
    lam = sum(r * r * wi for r, wi in zip(rs, w, strict=True)) / sum(w)
    assert ref.lambda0 == pytest.approx(lam, rel=1e-14)
    # lambda0 scales with l0^2, n0 does not depend on l0.
    ref2 = kernels.lattice_reference(2, 0.01, 0.021)
    assert ref2.n0 == pytest.approx(ref.n0, rel=1e-12)
    assert ref2.lambda0 == pytest.approx(ref.lambda0 * 1e-4, rel=1e-12)


def test_reference_values_3d_count():
    # re = 2.1 l0 on a cubic lattice: 6 + 12 + 8 + 6 neighbours (r = 1, sqrt2, sqrt3, 2).
    re = 2.1
    groups = {1.0: 6, math.sqrt(2): 12, math.sqrt(3): 8, 2.0: 6}
    n0 = sum(k * (re / r + r / re - 2) for r, k in groups.items())
    assert kernels.lattice_reference(3, 1.0, re).n0 == pytest.approx(n0, rel=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_operators_exact_in_bulk(dim):
    l0, re = 0.01, 0.021
    n = 11 if dim == 2 else 9
    x = lattice(dim, n, l0)
    idx = brute_idx(x, re)
    tag = jnp.zeros(len(x), jnp.int8) + Tag.FLUID
    xj = jnp.asarray(x)
    ref = kernels.lattice_reference(dim, l0, re)
    centre = np.argmin(np.sum((x - x.mean(0)) ** 2, axis=1))
    bulk = np.all(np.abs(x - x[centre]) <= 2 * l0 + 1e-12, axis=1)

    # number density (9) equals n0 in the bulk
    nd = kernels.number_density(xj, idx, tag, re, l0)
    np.testing.assert_allclose(nd[bulk], ref.n0, rtol=1e-12)

    # gradient (2) of a linear pressure is exact in the bulk
    a = np.arange(1, dim + 1) * 100.0
    p = jnp.asarray(x @ a + 5e3)
    grad = kernels.pressure_gradient(xj, idx, tag, p, re, ref, l0)
    np.testing.assert_allclose(
        np.asarray(grad)[bulk], np.broadcast_to(a, (bulk.sum(), dim)), rtol=1e-10
    )

    # Laplacian (3) of |x|^2 is 2d in the bulk
    u = np.zeros_like(x)
    u[:, 0] = np.sum(x * x, axis=1)
    lap = kernels.laplacian(xj, idx, tag, jnp.asarray(u), re, ref, l0)
    np.testing.assert_allclose(np.asarray(lap)[bulk, 0], 2 * dim, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(lap)[bulk, 1:], 0, atol=1e-9)


def test_dummies_count_in_density_but_not_in_gradient():
    l0, re = 1.0, 2.1
    x = lattice(2, 9, l0)
    idx = brute_idx(x, re)
    tag = np.full(len(x), Tag.FLUID, np.int8)
    tag[x[:, 1] < 1.5] = Tag.DUMMY
    xj, tag = jnp.asarray(x), jnp.asarray(tag)
    ref = kernels.lattice_reference(2, l0, re)
    centre = 4 * 9 + 4
    assert float(kernels.number_density(xj, idx, tag, re, l0)[centre]) == pytest.approx(
        ref.n0
    )
    # uniform pressure: dummies push nobody, so a particle beside them has only
    # its partners above in the sum and its gradient points up, away from them
    g = kernels.pressure_gradient(xj, idx, tag, jnp.ones(len(x)), re, ref, l0)
    row2 = 4 * 9 + 2
    assert float(g[row2, 1]) > 0.5
    assert abs(float(g[centre, 1])) < 1e-12  # out of the dummies' reach: balanced


def collision_impulse(x, idx, tag, v, distance, restitution, safe_r):
    """Summed ``kernels.collision_term`` of every particle, (N, d) m/s
    (unmasked), by one ``field_sum`` pass."""

    def term(pr, v_i, v_j):
        return kernels.collision_term(
            pr, kernels.difference(v_j, v_i), distance, restitution
        )

    rows = idx.shape[0]
    return kernels.field_sum(
        term, x, v, tag, idx, rows, jnp.zeros_like(v[:rows]), safe_r
    )


def test_collision_stops_closing_pair_and_keeps_momentum():
    x = jnp.asarray([[0.0, 0.0], [0.8, 0.0]])
    v = jnp.asarray([[1.0, 0.0], [-1.0, 0.0]])
    idx = jnp.asarray([[1], [0]], jnp.int32)
    tag = jnp.zeros(2, jnp.int8)
    v_new = v + collision_impulse(x, idx, tag, v, 0.85, 0.2, 1.0)
    np.testing.assert_allclose(v_new.sum(0), 0.0, atol=1e-15)  # momentum
    np.testing.assert_allclose(v_new[:, 0], [-0.2, 0.2], rtol=1e-12)  # restitution 0.2
    # a separating pair, or one beyond the distance, is left alone
    assert np.allclose(collision_impulse(x, idx, tag, -v, 0.85, 0.2, 1.0), 0)
    assert np.allclose(collision_impulse(x * 1.2, idx, tag, v, 0.85, 0.2, 1.0), 0)
    # against a wall particle the fluid particle takes the whole impulse
    wall = jnp.asarray([0, 1], jnp.int8)
    hit = collision_impulse(x, idx, wall, v.at[1].set(0.0), 0.85, 0.2, 1.0)
    np.testing.assert_allclose(hit[0, 0], -1.2, rtol=1e-12)


def test_fused_pass_has_the_derivatives_of_plain_sums(monkeypatch):
    """Reverse-mode derivatives of a neighbour sum by the one fused pass
    (``field_sum``: a variadic reduction with its own JVP rule,
    ``kernels.sum_pairs``) equal those of the same pass summed with plain
    ``jnp.sum``, on a jittered lattice with a wall layer and list rows for
    fluid and walls only."""
    import jax

    l0, re = 1.0, 2.1
    rng = np.random.default_rng(3)
    x = lattice(2, 8, l0) + rng.uniform(-0.2, 0.2, (64, 2))
    wall = np.stack([np.arange(-2, 10) * l0, np.full(12, -1.0)], 1)
    x = np.concatenate([x, wall, wall - [0.0, l0]])
    tag = jnp.asarray([Tag.FLUID] * 64 + [Tag.WALL] * 12 + [Tag.DUMMY] * 12, jnp.int8)
    idx = brute_idx(x, 2.7 * l0)[:76]
    ref = kernels.lattice_reference(2, l0, re)
    u = jnp.asarray(rng.normal(size=(len(x), 2)))
    p = jnp.asarray(rng.uniform(0, 5, len(x)))
    w = jnp.asarray(rng.normal(size=(64, 2)))

    def loss(xs, u, p):
        n = kernels.number_density(xs, idx, tag, re, l0, 76)
        g = kernels.pressure_gradient(xs, idx, tag, p, re, ref, l0, 64)

        def term(pairs, u_i, u_j):
            du = kernels.difference(u_j, u_i)
            lap = kernels.laplacian_term(pairs, du, re)
            hit = kernels.collision_term(pairs, du, 1.5 * l0, 0.2)
            return jax.tree.map(jnp.add, lap, hit)

        lap = kernels.field_sum(term, xs, u, tag, idx, 64, jnp.zeros((64, 2)), l0)
        return jnp.sum(n**2) + jnp.sum(w * g * g) + jnp.sum(w * lap**2)

    args = (jnp.asarray(x), u, p)
    fused = jax.grad(loss, argnums=(0, 1, 2))(*args)
    monkeypatch.setattr(
        kernels, "sum_pairs", lambda terms: tuple(jnp.sum(t, axis=1) for t in terms)
    )
    plain = jax.grad(loss, argnums=(0, 1, 2))(*args)
    for a, b in zip(fused, plain, strict=True):
        scale = float(jnp.max(jnp.abs(a)))
        assert scale > 0.1
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("dim", [2, 3])
def test_column_sum_equals_field_sum_with_its_derivatives(dim):
    """The list taken a column at a time (``column_sum``, a scan over the
    columns) sums the same pairs as the one fused pass (``field_sum``):
    scalar and vector sums of own and neighbour fields, and their
    reverse-mode derivatives, agree to round-off on a jittered lattice with
    a wall layer, empty slots and list rows for the fluid only."""
    l0, re = 1.0, 2.1
    rng = np.random.default_rng(5)
    x = lattice(dim, 5, l0) + rng.uniform(-0.2, 0.2, (5**dim, dim))
    fluid = len(x)
    wall = x[x[:, -1] < 0.5 * l0] - np.eye(dim)[-1] * l0
    x = np.concatenate([x, wall])
    tag = jnp.asarray([Tag.FLUID] * fluid + [Tag.WALL] * len(wall), jnp.int8)
    idx = brute_idx(x, 2.7 * l0)
    assert bool(jnp.any(idx[:fluid] == len(x)))  # empty slots in summed rows
    u = jnp.asarray(rng.normal(size=(len(x), dim)))
    p = jnp.asarray(rng.uniform(0, 5, len(x)))
    w = jnp.asarray(rng.normal(size=(fluid, dim)))

    def term(pairs, own, nb):
        return {
            "n": kernels.density_term(pairs, re),
            "grad": kernels.gradient_term(pairs, own["p"] + nb["p"], re),
            "lap": kernels.laplacian_term(
                pairs, kernels.difference(nb["u"], own["u"]), re
            ),
        }

    def loss(sum_of, xs, u, p):
        init = {
            "n": jnp.zeros(fluid),
            "grad": jnp.zeros((fluid, dim)),
            "lap": jnp.zeros((fluid, dim)),
        }
        s = sum_of(term, xs, {"u": u, "p": p}, tag, idx, fluid, init, l0)
        return (
            jnp.sum(s["n"] ** 2) + jnp.sum(w * s["grad"]) + jnp.sum(w * s["lap"] ** 2)
        )

    args = (jnp.asarray(x), u, p)
    fused, by_column = (
        partial(loss, f) for f in (kernels.field_sum, kernels.column_sum)
    )
    derivatives = (jax.grad(f, argnums=(0, 1, 2))(*args) for f in (fused, by_column))
    pairs = [(fused(*args), by_column(*args)), *zip(*derivatives, strict=True)]
    for a, b in pairs:
        scale = float(jnp.max(jnp.abs(a)))
        assert scale > 0.1
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale)


def _stored_pair_arrays(fn, args, pairs: int) -> list[str]:
    """Float arrays with a value per pair (>= ``pairs`` elements) that the
    compiled ``fn`` stores between its loops: results of the instructions
    of every computation but the fused ones (whose values stay in registers)."""
    import re

    import jax

    hlo = jax.jit(fn).lower(*args).compile().as_text()
    stored, inside_fusion = [], False
    for line in hlo.splitlines():
        head = re.match(r"^(ENTRY )?%(\S+) ", line)
        if head:  # a computation starts
            inside_fusion = head.group(1) is None and "fused" in head.group(2)
            continue
        if inside_fusion:
            continue
        result = re.match(r"\s*(?:ROOT )?%\S+ = (\([^)]*\)|\S+)", line)
        if result is None:
            continue
        for dims in re.findall(r"f\d\d\[([\d,]+)\]", result.group(1)):
            if math.prod(int(v) for v in dims.split(",")) >= pairs:
                stored.append(line.strip()[:120])
    return stored


def test_predictor_and_gradient_passes_store_nothing_per_pair():
    """The predictor (Laplacian + collision guard) and the pressure gradient
    each compile to one loop over the pairs: no value per pair is stored
    between loops. A second comparison of the distance r had XLA split the
    predictor into six loops with the gathered coordinates stored between
    (slower, ``kernels.Pairs``); this guards that it stays one."""
    from emps_jax import config, fluid
    from emps_jax.rollout import Simulation

    cfg = config.load("dam_break_2d", ["numerics.l0=0.002", "numerics.dtype=float32"])
    sim = Simulation.from_config(cfg)
    pt, st, p = sim.state.particles, sim.static, sim.params
    assert st.viscous and st.collision  # both predictor terms on
    assert p.nu > 0 and p.collision_distance > 0
    nbr = sim.neighbours.allocate(pt.x)
    moving, _ = fluid.row_counts(np.asarray(pt.tag))
    assert st.rows[0] == moving  # the rows predictor_sums visits
    pairs = moving * nbr.idx.shape[1]
    v = pt.v + 0.01

    # the physical numbers are arguments, as in the step
    def predictor(params, x, v, idx, tag):
        return fluid.predictor_sums(st, params, x, v, tag, idx)

    def gradient(params, x, idx, tag, pr):
        ref = params.ref_gradient
        return kernels.pressure_gradient(
            x, idx, tag, pr, st.re_gradient, ref, st.l0, moving
        )

    args = (p, pt.x, nbr.idx, pt.tag)
    assert pt.x.dtype == jnp.float32
    assert _stored_pair_arrays(predictor, (p, pt.x, v, nbr.idx, pt.tag), pairs) == []
    assert _stored_pair_arrays(gradient, args + (pt.x[:, 0] * 1e3,), pairs) == []


def test_stabilised_pass_builds_no_array_of_all_pairs():
    """The stabilised scheme's one pass (gradient, density diffusion and
    shifting sums, ``fluid.stabilised_sums``, taken a column of the list at
    a time) builds no float array with a value for every pair (rows, K):
    the columns' terms are added to the sums, not kept. Each column's
    shared values are stored as (rows,) arrays, which this does not see."""
    from emps_jax import config, fluid
    from emps_jax.rollout import Simulation

    sets = ["numerics.l0=0.002", "numerics.dtype=float32", "numerics.scheme=stabilised"]
    sim = Simulation.from_config(config.load("dam_break_2d", sets))
    pt, st = sim.state.particles, sim.static
    assert st.continuity and st.diffusion and st.shifting  # every term on
    nbr = sim.neighbours.allocate(pt.x)
    moving, _ = fluid.row_counts(np.asarray(pt.tag))
    pairs = moving * nbr.idx.shape[1]

    def stabilised(params, x, n, pr, idx, tag):
        return fluid.stabilised_sums(st, params, x, n, pr, idx, tag)

    args = (sim.params, pt.x, pt.x[:, 1] + 1.0, pt.x[:, 0] * 1e3, nbr.idx, pt.tag)
    assert pt.x.dtype == jnp.float32
    assert _stored_pair_arrays(stabilised, args, pairs) == []


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_gradient_does_not_see_the_pressure_level_on_a_disordered_cloud(dim):
    """On a shaken lattice (2)'s P_i + P_j term errs in proportion to the
    pressure level P_i / l0; the corrected gradient's error, (P_i - P_hat_i)
    times the imbalance, is of the size of the gradient itself and does not
    change when a constant is added to P (the held deck's buoyancy error,
    docs/loads.md). On the perfect lattice the two are exact and agree."""
    l0, re = 0.01, 0.021
    n = 11 if dim == 2 else 9
    rng = np.random.default_rng(7)
    perfect = lattice(dim, n, l0)
    centre = np.argmin(np.sum((perfect - perfect.mean(0)) ** 2, axis=1))
    bulk = np.all(np.abs(perfect - perfect[centre]) <= 2 * l0 + 1e-12, axis=1)
    a = np.arange(1, dim + 1) * 100.0
    ref = kernels.lattice_reference(dim, l0, re)
    tag = jnp.zeros(len(perfect), jnp.int8) + Tag.FLUID

    def errors(x, level):
        idx, xj = brute_idx(x, re), jnp.asarray(x)
        p = jnp.asarray(x @ a + level)
        grad = kernels.pressure_gradient(xj, idx, tag, p, re, ref, l0, corrected=True)
        paper = kernels.pressure_gradient(xj, idx, tag, p, re, ref, l0)
        return (np.asarray(g)[bulk] - a for g in (grad, paper))

    corrected, paper = errors(perfect, 5e3)
    np.testing.assert_allclose(corrected, 0.0, atol=1e-8 * a.max())
    np.testing.assert_allclose(paper, 0.0, atol=1e-8 * a.max())
    shaken = perfect + 0.1 * l0 * rng.uniform(-1, 1, perfect.shape)
    low, paper_low = errors(shaken, 5e3)
    high, paper_high = errors(shaken, 5e4)
    np.testing.assert_allclose(high, low, atol=1e-7 * a.max())
    size = np.linalg.norm(a)
    assert np.sqrt(np.mean(np.sum(low**2, axis=1))) < size
    assert np.sqrt(np.mean(np.sum(paper_high**2, axis=1))) > 10 * size
    assert np.sqrt(np.mean(np.sum(paper_high**2, axis=1))) > 5 * np.sqrt(
        np.mean(np.sum(paper_low**2, axis=1))
    )


def test_corrected_gradient_pushes_pairs_apart_and_falls_back_where_neighbours_are_few():
    """P_j - P_hat_i >= 0 on every pair, so in a uniform P the corrected
    gradient is 0 (not (2)'s P_i-sized push), and a pair alone on a line
    (det C = 0) takes the uncorrected sum instead of a division by 0."""
    l0, re = 0.01, 0.021
    ref = kernels.lattice_reference(2, l0, re)
    x = jnp.asarray([[0.0, 0.0], [l0, 0.0]])
    tag = jnp.zeros(2, jnp.int8) + Tag.FLUID
    idx = jnp.asarray([[1], [0]])
    flat = kernels.pressure_gradient(
        x, idx, tag, jnp.asarray([500.0, 500.0]), re, ref, l0, corrected=True
    )
    np.testing.assert_allclose(np.asarray(flat), 0.0, atol=1e-12)
    p = jnp.asarray([100.0, 300.0])
    got = np.asarray(
        kernels.pressure_gradient(x, idx, tag, p, re, ref, l0, corrected=True)
    )
    w = kernels.weight_gradient(l0, re)
    plain = 2 / ref.n0_grad * 200.0 * w / l0  # (P_j - P_hat_i) / r w, along +x at 0
    np.testing.assert_allclose(got, [[plain, 0.0], [0.0, 0.0]], rtol=1e-12)
    assert np.all(np.isfinite(got))


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_gradient_solves_the_corrective_matrix(dim):
    """C^-1 g by the adjugate equals a linear solve for random symmetric
    positive-definite C (off-diagonal entries included); at det C on either
    side of the floor it switches between C^-1 g and g, and its derivative
    stays finite where det C = 0."""
    rng = np.random.default_rng(3)
    ref = kernels.lattice_reference(dim, 0.01, 0.021)
    scale = float(kernels.gradient_scale(dim, ref))
    upper = [(a, b) for a in range(dim) for b in range(a, dim)]
    mats, gs = [], []
    for _ in range(20):
        a = rng.normal(size=(dim, dim))
        mats.append(a @ a.T + 0.5 * np.eye(dim))
        gs.append(rng.normal(size=dim))
    for det_target in (
        kernels.CORRECTION_FLOOR * 1.01,
        kernels.CORRECTION_FLOOR * 0.99,
    ):
        mats.append(np.diag([det_target] + [1.0] * (dim - 1)))
        gs.append(rng.normal(size=dim))
    mats, gs = np.array(mats), np.array(gs)
    m_sum = tuple(jnp.asarray(mats[:, a, b] / scale) for a, b in upper)
    got = np.asarray(
        kernels.corrected_gradient(jnp.asarray(gs / scale), m_sum, dim, ref)
    )
    want = np.linalg.solve(mats, gs[..., None])[..., 0]
    want[-1] = gs[-1]  # below the floor: g itself
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)

    def total(entry):  # a singular C (a pair on a line): det = 0
        m = [jnp.asarray([entry if k == 0 else 0.0]) for k in range(len(upper))]
        return jnp.sum(
            kernels.corrected_gradient(jnp.ones((1, dim)), tuple(m), dim, ref)
        )

    assert np.isfinite(float(jax.grad(total)(1.0)))
