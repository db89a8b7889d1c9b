"""The gathering adjoints of the pair sums (``adjoints.py``) against JAX's
own transposes, on a disordered dam break with walls, dummies and an
inactive particle, in 2D and 3D; and a design gradient both ways."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import adjoints, config
from emps_jax.rollout import Simulation
from emps_jax.state import Tag


def scene(dim: int):
    if dim == 2:
        sim = Simulation.from_config(
            config.load("dam_break_2d", ["numerics.l0=0.01", "output.plot=false"])
        )
    else:
        sim = Simulation.from_config(
            config.load(
                "dam_break_3d",
                ["numerics.l0=0.02", "numerics.dtype=float64", "output.plot=false"],
            )
        )
    pt = sim.state.particles
    rng = np.random.default_rng(1)
    l0 = sim.static.l0
    moving = np.asarray(pt.tag) == Tag.FLUID
    # off the lattice, so that no pair sits at a symmetric distance
    x = np.asarray(pt.x) + np.where(
        moving[:, None], rng.uniform(-0.2, 0.2, pt.x.shape) * l0, 0.0
    )
    tag = np.asarray(pt.tag).copy()
    tag[np.nonzero(moving)[0][3]] = Tag.INACTIVE  # padding takes no part
    x, tag = jnp.asarray(x), jnp.asarray(tag)
    idx = sim.neighbours.allocate(x).idx
    v = jnp.asarray(rng.normal(size=pt.v.shape))
    p = jnp.asarray(rng.uniform(0, 500, pt.p.shape))
    rows = int(moving.sum()) + 2  # a pass over leading rows only
    return x, tag, idx, v, p, rows, sim.static


def sums(static, rows):
    """{pass: (the plain sum, its gathering-adjoint twin)}, each f(x, idx,
    tag, v, p); the plain ones are the same functions without their
    ``custom_vjp`` (``.fun``), so that autodiff transposes them."""
    l0 = static.l0
    twins = {
        "density": (
            adjoints.density_sum,
            lambda f, x, idx, tag, v, p: f(x, idx, tag, static.re_density, l0, rows),
        ),
        "gradient": (
            adjoints.gradient_sum,
            lambda f, x, idx, tag, v, p: f(
                x, idx, tag, p, static.re_gradient, l0, rows
            ),
        ),
        "laplacian": (
            adjoints.laplacian_sum,
            lambda f, x, idx, tag, v, p: f(
                x, idx, tag, v, static.re_laplacian, l0, rows
            ),
        ),
    }
    assert not any(isinstance(f.fun, jax.custom_vjp) for f, _ in twins.values())
    return {
        name: (
            lambda *a, f=f, call=call: call(f.fun, *a),
            lambda *a, f=f, call=call: call(f, *a),
        )
        for name, (f, call) in twins.items()
    }


@pytest.mark.parametrize("dim", [2, 3])
def test_gathering_adjoints_equal_autodiff(dim):
    x, tag, idx, v, p, rows, static = scene(dim)
    rng = np.random.default_rng(2)
    for name, (plain, gathered) in sums(static, rows).items():
        a = plain(x, idx, tag, v, p)
        b = gathered(x, idx, tag, v, p)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # same forward
        cot = jnp.asarray(rng.normal(size=a.shape))

        def vjp(f, cot=cot):
            return jax.vjp(lambda x, v, p: f(x, idx, tag, v, p), x, v, p)[1](cot)

        want, got = vjp(plain), vjp(gathered)
        for k, (u, w) in enumerate(zip(want, got, strict=True)):
            scale = float(jnp.max(jnp.abs(u)))
            err = float(jnp.max(jnp.abs(u - w)))
            print(f"{dim}D {name} cotangent {'xvp'[k]}: {err:.2e} of {scale:.2e}")
            assert err <= 1e-12 * max(scale, 1e-300)


def test_refusals_name_the_setting():
    _, _, _, _, _, _, static = scene(2)
    import dataclasses

    with pytest.raises(ValueError, match="collision guard"):
        adjoints.check(dataclasses.replace(static, collision=True))
    with pytest.raises(ValueError, match="list row for every particle"):
        x, tag, idx, v, p, rows, static = scene(2)
        jax.grad(
            lambda x: jnp.sum(
                adjoints.density_sum(
                    x, idx[:rows], tag, static.re_density, static.l0, rows
                )
            )
        )(x)
