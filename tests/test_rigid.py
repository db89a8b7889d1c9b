import jax
import jax.numpy as jnp
import numpy as np
import pytest

from emps_jax import rigid


def box_particles(n, l0):
    axes = [(np.arange(k) + 0.5) * l0 for k in n]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(n))


def make_body(x, m, l0, dim, omega=(0.0, 0.0, 0.0), self_inertia=True):
    """(Bodies, BodyParams, com) of one body of particles x (M, dim) with
    masses m; without ``self_inertia`` the body is its point masses alone
    (the self term m l0^2 / 6 that ``rigid.mass_properties`` always adds
    taken out again)."""
    mass, com, inertia = rigid.mass_properties(x, m, l0, dim)
    if not self_inertia:
        inertia = inertia - jnp.eye(3) * mass * l0 * l0 / 6.0
    com = np.asarray(com)
    offset = np.zeros((len(x), 3))
    offset[:, :dim] = x - com[:dim]
    bodies = rigid.Bodies(
        x=jnp.asarray(com)[None],
        q=jnp.asarray([[1.0, 0, 0, 0]]),
        v=jnp.zeros((1, 3)),
        omega=jnp.asarray([omega]),
    )
    prm = rigid.BodyParams(
        mass=jnp.asarray(mass)[None],
        inertia=jnp.asarray(inertia)[None],
        offset=jnp.asarray(offset),
        particle_mass=jnp.asarray(m),
        inv_rho=jnp.ones(len(x)),
    )
    return bodies, prm, com


def project(bodies, prm, body_id, v_old, v_hat, dt, planar, held=None):
    """The whole passively-moving-solid step, (13)-(15): ``rigid.loads``
    then ``rigid.move``. Returns (bodies at k+1, F, N, particle positions,
    velocities)."""
    force, torque = rigid.loads(bodies, prm, body_id, v_old, v_hat, dt, planar)
    new, xp, vp = rigid.move(bodies, prm, force, torque, body_id, dt, held)
    return new, force, torque, xp, vp


def test_filled_box_gets_the_continuous_inertia():
    l0, n = 0.01, (4, 6, 10)
    x = box_particles(n, l0)
    rho = 500.0
    m = np.full(len(x), rho * l0**3)
    mass, com, inertia = rigid.mass_properties(x, m, l0, 3)
    mass, com, inertia = float(mass), np.asarray(com), np.asarray(inertia)
    a, b, c = (k * l0 for k in n)
    assert mass == pytest.approx(rho * a * b * c)
    np.testing.assert_allclose(com, [a / 2, b / 2, c / 2])
    np.testing.assert_allclose(
        np.diag(inertia),
        mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]),
        rtol=1e-12,
    )
    np.testing.assert_allclose(inertia - np.diag(np.diag(inertia)), 0, atol=1e-15)


@pytest.mark.parametrize("self_inertia", [False, True])
def test_projection_conserves_momentum_of_the_particles(self_inertia):
    rng = np.random.default_rng(3)
    l0 = 0.01
    x = box_particles((5, 3, 4), l0)
    m = rng.uniform(0.5, 1.5, len(x)) * 1e-3
    bodies, prm, com = make_body(
        x, m, l0, 3, omega=(0.3, -0.2, 0.5), self_inertia=self_inertia
    )
    r_rel = jnp.asarray(x - com)
    v_old = bodies.v[0] + jnp.cross(bodies.omega[0], r_rel)
    v_hat = v_old + jnp.asarray(rng.normal(size=(len(x), 3)))
    dt = 1e-4
    mi = jnp.asarray(m)
    ids = jnp.zeros(len(x), int)
    new, force, torque, x_new, v_new = project(
        bodies, prm, ids, v_old, v_hat, dt, False
    )
    # linear momentum of the particles after the fluid step = the body's at k+1 (13), (11)
    p_hat = jnp.sum(mi[:, None] * v_hat, 0)
    np.testing.assert_allclose(jnp.sum(mi[:, None] * v_new, 0), p_hat, rtol=1e-12)
    np.testing.assert_allclose(prm.mass[0] * new.v[0], p_hat, rtol=1e-12)

    # angular momentum about the centre of mass (14), (12): the body gains what
    # the fluid step gave its particles
    def moment(arm, v):
        return jnp.sum(jnp.cross(arm, mi[:, None] * v), 0)

    gained = (
        rigid.angular_momentum(new, prm.inertia)[0]
        - rigid.angular_momentum(bodies, prm.inertia)[0]
    )
    given = moment(r_rel, v_hat) - moment(r_rel, v_old)
    np.testing.assert_allclose(gained, given, rtol=1e-10, atol=1e-18)
    if not self_inertia:  # point masses: (15) hands back exactly that momentum
        arm = x_new - new.x[0]
        np.testing.assert_allclose(moment(arm, v_new), moment(r_rel, v_hat), rtol=1e-10)
    # the particles stay a rigid set
    d_old = np.linalg.norm(x[:, None] - x[None], axis=-1)
    d_new = np.linalg.norm(
        np.asarray(x_new)[:, None] - np.asarray(x_new)[None], axis=-1
    )
    np.testing.assert_allclose(d_new, d_old, atol=1e-14)
    np.testing.assert_allclose(
        force[0], jnp.sum(mi[:, None] * (v_hat - v_old), 0) / dt, rtol=1e-12
    )


def test_free_fall():
    l0 = 0.01
    x = box_particles((3, 3), l0)
    m = np.full(len(x), 0.1)
    bodies, prm, com = make_body(x, m, l0, 2)
    g = jnp.asarray([0.0, -9.81, 0.0])
    dt, steps = 1e-3, 1000
    ids = jnp.zeros(len(x), int)

    def step(b, _):
        v_old = jnp.broadcast_to(b.v[0], (len(x), 3))
        b, *_ = project(b, prm, ids, v_old, v_old + dt * g, dt, True)
        return b, None

    final, _ = jax.lax.scan(step, bodies, None, length=steps)
    t = dt * steps
    np.testing.assert_allclose(final.v[0], g * t, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        final.x[0] - bodies.x[0], 0.5 * g * t * t, rtol=1e-10, atol=1e-14
    )


def test_torque_free_asymmetric_body():
    inertia = jnp.diag(jnp.asarray([1.0, 2.0, 3.0]))
    omega0 = jnp.asarray(
        [0.1, 2.0, 0.1]
    )  # near the unstable middle axis: a demanding case
    bodies = rigid.Bodies(
        x=jnp.zeros((1, 3)),
        q=jnp.asarray([[1.0, 0, 0, 0]]),
        v=jnp.zeros((1, 3)),
        omega=omega0[None],
    )
    prm = rigid.BodyParams(
        mass=jnp.ones(1),
        inertia=inertia[None],
        offset=jnp.zeros((1, 3)),
        particle_mass=jnp.zeros(1),
        inv_rho=jnp.ones(1),
    )
    dt, steps = 1e-3, 10_000
    empty = (jnp.zeros(1, int), jnp.zeros((1, 3)), jnp.zeros((1, 3)))

    def step(b, _):
        b, *_ = project(b, prm, *empty, dt, False)
        return b, (b.q[0], b.omega[0])

    final, (qs, omegas) = jax.lax.scan(step, bodies, None, length=steps)
    l0 = rigid.angular_momentum(bodies, prm.inertia)[0]
    ls = jax.vmap(lambda q, w: rigid.world_inertia(q, inertia) @ w)(qs, omegas)
    energy = jax.vmap(lambda q, w: 0.5 * w @ rigid.world_inertia(q, inertia) @ w)(
        qs, omegas
    )
    e0 = 0.5 * omega0 @ inertia @ omega0
    print(
        f"max |L - L0|/|L0| = {float(jnp.max(jnp.linalg.norm(ls - l0, axis=1)) / jnp.linalg.norm(l0)):.2e}, "
        f"max |E - E0|/E0 = {float(jnp.max(jnp.abs(energy - e0)) / e0):.2e}"
    )
    np.testing.assert_allclose(jnp.linalg.norm(qs, axis=1), 1.0, atol=1e-12)
    assert float(jnp.max(jnp.linalg.norm(ls - l0, axis=1)) / jnp.linalg.norm(l0)) < 1e-6
    assert float(jnp.max(jnp.abs(energy - e0)) / e0) < 1e-6

    # Euler's equations in the body frame, integrated finely with RK4, give the same body-frame omega
    def euler(w):
        i = jnp.asarray([1.0, 2.0, 3.0])
        return jnp.asarray(
            [
                (i[1] - i[2]) * w[1] * w[2] / i[0],
                (i[2] - i[0]) * w[2] * w[0] / i[1],
                (i[0] - i[1]) * w[0] * w[1] / i[2],
            ]
        )

    def rk4(w, _):
        h = dt / 4
        for _ in range(4):
            k1 = euler(w)
            k2 = euler(w + 0.5 * h * k1)
            k3 = euler(w + 0.5 * h * k2)
            k4 = euler(w + h * k3)
            w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return w, w

    _, ref = jax.lax.scan(rk4, omega0, None, length=steps)
    body = jax.vmap(lambda q, w: rigid.rotation_matrix(q).T @ w)(qs, omegas)
    err = float(jnp.max(jnp.linalg.norm(body - ref, axis=1)) / jnp.linalg.norm(omega0))
    print(
        f"body-frame omega against Euler's equations (RK4): max relative error {err:.2e}"
    )
    assert err < 1e-3
