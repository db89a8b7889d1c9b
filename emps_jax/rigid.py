"""Rigid bodies: unit quaternions, mass properties from particles, and the
passively-moving-solid projection (13)-(15) of method.md section 3.

Math functions act on one item (``rotate(q, v)``); batch with ``vmap`` at the
call site. Quaternions are (w, x, y, z) and map body to world frame. 2D bodies
use the same 3-vector code with motion in the x-y plane and rotation about z.

Angular motion is advanced through the world-frame angular momentum L:
L^{k+1} = L^k + dt N (eq. 12 in conservative form, so that the gyroscopic term
omega x (I omega) is carried exactly), omega = I_world^{-1} L with
I_world = R I_body R^T, and the orientation by the exact exponential of a
midpoint angular velocity, then renormalised.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product a b. a, b: (4,)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def rotation_matrix(q: Array) -> Array:
    """(3, 3) rotation of the unit quaternion q (4,)."""
    w, x, y, z = q
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotate(q: Array, v: Array) -> Array:
    """v (3,) from body to world frame by q (4,)."""
    return rotation_matrix(q) @ v


def quat_exp(omega: Array, dt) -> Array:
    """The unit quaternion of a rotation by omega dt (omega (3,) rad/s)."""
    angle = jnp.sqrt(jnp.sum(omega * omega)) * dt
    safe = jnp.where(angle > 0, angle, 1.0)
    axis = jnp.where(angle > 0, omega * dt / safe, jnp.zeros(3))
    return jnp.concatenate([jnp.cos(0.5 * angle)[None], jnp.sin(0.5 * angle) * axis])


def world_inertia(q: Array, inertia_body: Array) -> Array:
    """I_world = R I_body R^T, (3, 3)."""
    r = rotation_matrix(q)
    return r @ inertia_body @ r.T


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Bodies:
    """The evolving part of B rigid bodies (world frame).

    x: (B, 3) centre of mass, m.  q: (B, 4) orientation (w, x, y, z).
    v: (B, 3) m/s.  omega: (B, 3) rad/s.
    """

    x: Array
    q: Array
    v: Array
    omega: Array

    @classmethod
    def at_rest(cls, com, dtype) -> Bodies:
        """Bodies at rest, unrotated, with centres of mass ``com`` (B, 3) m."""
        com = jnp.asarray(com, dtype)
        nb = com.shape[0]
        unit = jnp.asarray([1.0, 0.0, 0.0, 0.0], dtype)
        zero = jnp.zeros((nb, 3), dtype)
        return cls(x=com, q=jnp.tile(unit, (nb, 1)), v=zero, omega=zero)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BodyParams:
    """What the bodies are made of (constant in a run; a ``Params`` leaf).

    mass: (B,) kg.  inertia: (B, 3, 3) body-frame inertia about the centre
    of mass, kg m^2.  offset: (M, 3) body-frame position of each body
    particle relative to its body's centre of mass, m.  particle_mass: (M,)
    kg, rho_body l0^d.  inv_rho: (M,) 1 / rho_body, m^3/kg, which turns the
    fluid's push -<grad P> into an acceleration (method.md section 3).
    """

    mass: Array
    inertia: Array
    offset: Array
    particle_mass: Array
    inv_rho: Array


def angular_momentum(bodies: Bodies, inertia: Array) -> Array:
    """(B, 3) world-frame L = I_world omega, kg m^2/s; inertia (B, 3, 3)."""
    iw = jax.vmap(world_inertia)(bodies.q, inertia)
    return jnp.einsum("bij,bj->bi", iw, bodies.omega)


def mass_properties(x: Array, mass: Array, l0: float, dim: int):
    """Mass, centre of mass and inertia of a body made of particles.

    x: (M, d) positions, m; mass: (M,) kg. Each particle counts as a point
    mass plus its own inertia as a uniform square (2D, about z) or cube (3D)
    of side l0, m l0^2 / 6 about each axis, so that a filled box gets the
    inertia of the continuous box exactly. In 2D the z-x and z-y products
    are zeroed: a planar body rotates about z only. Returns (mass (),
    com (3,), inertia (3, 3)), JAX arrays (differentiable in x); 2D
    positions are padded with z = 0.
    """
    x = jnp.asarray(x)
    mass = jnp.asarray(mass, x.dtype)
    x3 = jnp.pad(x, ((0, 0), (0, 3 - dim)))
    total = jnp.sum(mass)
    com = jnp.sum(mass[:, None] * x3, axis=0) / total
    r = x3 - com
    eye = jnp.eye(3, dtype=x3.dtype)
    inertia = jnp.sum(mass * jnp.sum(r * r, axis=1)) * eye - jnp.einsum(
        "m,mi,mj->ij", mass, r, r
    )
    inertia = inertia + eye * total * l0 * l0 / 6.0
    if dim == 2:
        keep = jnp.asarray([[1, 1, 0], [1, 1, 0], [0, 0, 1]], x3.dtype)
        inertia = inertia * keep
    return total, com, inertia


def loads(
    bodies: Bodies,
    prm: BodyParams,
    body_id: Array,
    v_old: Array,
    v_hat: Array,
    dt,
    planar: bool,
):
    """F and N on each body from its particles' momentum change, (13), (14).

    prm: the particles' masses (kg) and body-frame offsets from the centre
    of mass; body_id: (M,) body of each body particle; v_old, v_hat: (M, 3)
    particle velocities before and after the fluid step. The arms are
    r_i^k - r_g^k = R(q^k) offset. Returns
    (F (B, 3), N (B, 3)), N and N m (per metre of depth in 2D); F includes the
    weight, since the fluid step applied g to the body's particles.
    """
    nb = bodies.x.shape[0]
    r_rel = jax.vmap(rotate)(bodies.q[body_id], prm.offset)
    dp = prm.particle_mass[:, None] * (v_hat - v_old) / dt
    force = jax.ops.segment_sum(dp, body_id, nb)  # (13)
    torque = jax.ops.segment_sum(jnp.cross(r_rel, dp), body_id, nb)  # (14)
    if planar:
        force = force.at[:, 2].set(0.0)
        torque = torque.at[:, :2].set(0.0)
    return force, torque


def move(
    bodies: Bodies,
    prm: BodyParams,
    force: Array,
    torque: Array,
    body_id: Array,
    dt,
    held: Array | None = None,
):
    """Advance the bodies by (11), (12) and place their particles by (15).

    held: (B,) bool (optional): these bodies stay where they are with zero
    velocity (held by their bearings, ``bearings.py``). Returns (bodies at
    k+1, particle positions (M, 3) and velocities (M, 3) at k+1). The
    particles are placed rigidly, r_i^{k+1} = r_g^{k+1} + R(q^{k+1}) offset,
    and (15) is evaluated with these new arms, so that the particles carry
    exactly the body's momentum and angular momentum.
    """
    v_new = bodies.v + dt * force / prm.mass[:, None]  # (11)
    ang = angular_momentum(bodies, prm.inertia) + dt * torque  # (12), conservative
    q_new, omega_new = jax.vmap(_advance_rotation, in_axes=(0, 0, 0, 0, None))(
        bodies.q, bodies.omega, ang, prm.inertia, dt
    )
    x_new = bodies.x + 0.5 * dt * (bodies.v + v_new)
    if held is not None:
        keep = held[:, None]
        x_new = jnp.where(keep, bodies.x, x_new)
        q_new = jnp.where(keep, bodies.q, q_new)
        v_new = jnp.where(keep, 0.0, v_new)
        omega_new = jnp.where(keep, 0.0, omega_new)
    new = Bodies(x=x_new, q=q_new, v=v_new, omega=omega_new)
    arm = jax.vmap(rotate)(q_new[body_id], prm.offset)
    x_particles = x_new[body_id] + arm
    v_particles = v_new[body_id] + jnp.cross(omega_new[body_id], arm)  # (15)
    return new, x_particles, v_particles


def _advance_rotation(q, omega, ang, inertia_body, dt):
    """Orientation and omega at k+1 from the new angular momentum ``ang``:
    rotate by the midpoint omega (two fixed-point passes), renormalise."""
    mid = omega
    for _ in range(2):
        q_mid = quat_multiply(quat_exp(mid, 0.5 * dt), q)
        mid = jnp.linalg.solve(world_inertia(q_mid, inertia_body), ang)
    q_new = quat_multiply(quat_exp(mid, dt), q)
    q_new = q_new / jnp.sqrt(jnp.sum(q_new * q_new))
    omega_new = jnp.linalg.solve(world_inertia(q_new, inertia_body), ang)
    return q_new, omega_new
