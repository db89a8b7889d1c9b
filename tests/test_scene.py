import numpy as np
import pytest
from scipy.spatial import cKDTree

from emps_jax import config, kernels
from emps_jax.scene import build
from emps_jax.state import Tag


@pytest.mark.parametrize("dim", [2, 3])
def test_tank_walls_fill_the_reach_of_every_particle(dim):
    tank = [0.2, 0.1] if dim == 2 else [0.1, 0.06, 0.08]
    fluid = {"min": [0.0] * dim, "max": [0.05] * (dim - 1) + [0.06]}
    cfg = config.from_dict(
        {
            "scene": {"dim": dim, "tank": tank, "fluid": [fluid]},
            "numerics": {"l0": 0.01},
        }
    )
    sp = build(cfg)
    l0 = 0.01
    fl = sp.x[sp.tag == Tag.FLUID]
    assert len(fl) == 5 ** (dim - 1) * 6
    # fluid sits half a spacing inside the tank faces
    assert fl.min() == pytest.approx(0.5 * l0)
    # every fluid and wall particle near the floor sees a full lattice: n = n0
    ref = kernels.lattice_reference(dim, l0, 2.1 * l0)
    tree = cKDTree(sp.x)
    bottom = (sp.tag != Tag.DUMMY) & (sp.x[:, -1] < 0.02)
    lateral = np.all((sp.x[:, :-1] > 0.03) & (sp.x[:, :-1] < 0.04), axis=1)
    for i in np.nonzero(bottom & lateral & (sp.x[:, -1] < 0))[0]:  # wall particles
        d = np.array(
            [
                np.linalg.norm(sp.x[j] - sp.x[i])
                for j in tree.query_ball_point(sp.x[i], 2.1 * l0)
                if j != i
            ]
        )
        n = np.sum(2.1 * l0 / d + d / (2.1 * l0) - 2)
        assert n == pytest.approx(ref.n0, rel=1e-9)
    # the two wall layers carry pressure, the next ones are dummies
    floor = lateral & (sp.x[:, -1] < 0)
    depths = sorted({round(-z / l0 - 0.5) for z in sp.x[floor, -1]})
    assert depths == [0, 1, 2, 3]
    for i in np.nonzero(floor)[0]:
        layer = round(-sp.x[i, -1] / l0 - 0.5)
        assert sp.tag[i] == (Tag.WALL if layer < 2 else Tag.DUMMY)
    # domain: above the open top by the tank height
    assert sp.domain_hi[-1] == pytest.approx(2 * tank[-1])


def test_obstacle_becomes_wall():
    cfg = config.from_dict(
        {
            "scene": {
                "dim": 2,
                "tank": [0.3, 0.1],
                "fluid": [{"min": [0, 0], "max": [0.1, 0.05]}],
                "obstacles": [{"min": [0.2, 0.0], "max": [0.24, 0.04]}],
            },
            "numerics": {"l0": 0.01},
        }
    )
    sp = build(cfg)
    inside = np.all((sp.x > [0.2, 0.0]) & (sp.x < [0.24, 0.04]), axis=1)
    assert inside.sum() == 16
    assert set(sp.tag[inside]) <= {Tag.WALL, Tag.DUMMY}
    assert (sp.tag[inside] == Tag.WALL).sum() >= 12


def jittered(jitter, seed=0):
    cfg = config.from_dict(
        {
            "scene": {
                "tank": [0.2, 0.1],
                "fluid": [{"min": [0, 0], "max": [0.1, 0.05]}],
                "jitter": jitter,
                "seed": seed,
            },
            "numerics": {"l0": 0.01},
        }
    )
    return build(cfg)


def test_jitter_moves_the_fluid_only_within_its_bound_and_by_its_seed():
    lattice, member = jittered(0.0), jittered(0.2, seed=1)
    fluid = lattice.tag == Tag.FLUID
    np.testing.assert_array_equal(member.tag, lattice.tag)
    shift = (member.x - lattice.x) / 0.01
    np.testing.assert_array_equal(shift[~fluid], 0.0)  # walls as built
    assert np.abs(shift[fluid]).max() <= 0.2
    assert np.abs(shift[fluid]).max() > 0.15  # it is used, uniformly
    np.testing.assert_array_equal(jittered(0.2, seed=1).x, member.x)  # reproducible
    assert not np.array_equal(jittered(0.2, seed=2).x, member.x)


def test_too_large_a_jitter_is_refused_by_name():
    with pytest.raises(config.ConfigError, match=r"scene\.jitter .* got 0\.3"):
        config.validate(
            config.from_dict(
                {
                    "scene": {
                        "fluid": [{"min": [0, 0], "max": [0.1, 0.05]}],
                        "jitter": 0.3,
                    }
                }
            )
        )


def test_the_tank_is_built_whole_l0_long_and_a_moved_side_is_named():
    """1.61 m at l0 = 7.5 mm is 214.67 l0: the far wall's face lands at
    215 l0 = 1.6125 m, its first wall particles half a spacing beyond."""
    from emps_jax.scene import built_length, tank_notes

    l0 = 0.0075
    block = {"min": [0, 0], "max": [0.6, 0.3]}
    cfg = config.from_dict(
        {"scene": {"tank": [1.61, 0.6], "fluid": [block]}, "numerics": {"l0": l0}}
    )
    sp = build(cfg)
    np.testing.assert_allclose(sp.tank, [215 * l0, 80 * l0])
    assert built_length(1.61, l0) == sp.tank[0]  # what lobovsky.on_the_face uses
    walls = sp.x[(sp.tag == Tag.WALL) & (sp.x[:, 0] > 1.0) & (sp.x[:, 1] > 0)]
    np.testing.assert_allclose(walls[:, 0].min(), 215.5 * l0)
    (note,) = tank_notes(cfg, sp)  # the height, 80 l0, is exact
    assert "scene.tank[0] = 1.61 m is built 1.6125 m (215 l0" in note
    exact = config.from_dict(
        {"scene": {"tank": [1.6125, 0.6], "fluid": [block]}, "numerics": {"l0": l0}}
    )
    assert tank_notes(exact, build(exact)) == []


def test_a_float32_run_with_bodies_is_told_how_coarse_its_positions_are():
    """The body lies below 0.25 m, where float32 coordinates are multiples of
    2^-26 m = 1.5e-8 m: 1.5e-5 l0 at l0 = 1 mm, over the note's threshold,
    1.5e-6 l0 at 1 cm, under it; runs that do not round there, or have no
    body, get no note."""
    from emps_jax.scene import COARSE_POSITIONS, precision_notes

    def case(dtype, positions="", bodies=True, l0=0.001):
        body = {"min": [0.15, 0.1], "max": [0.2, 0.14], "density": 700.0}
        scene = {"tank": [0.25, 0.2], "fluid": [{"min": [0, 0], "max": [0.05, 0.05]}]}
        numerics = {"l0": l0, "dtype": dtype, "positions": positions}
        cfg = config.from_dict(
            {
                "scene": scene | {"bodies": [body] if bodies else []},
                "numerics": numerics,
            }
        )
        return precision_notes(cfg, build(cfg))

    assert 2.0**-26 / 0.001 > COARSE_POSITIONS > 2.0**-26 / 0.01
    (note,) = case("float32")
    assert "a multiple of 1.5e-08 m = 1e-05 l0" in note
    assert 'numerics.positions = "float64"' in note
    assert case("float32", l0=0.01) == []
    assert case("float32", "float64") == case("float64") == []
    assert case("float32", bodies=False) == []
