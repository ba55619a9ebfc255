"""Closed forms of the unloaded 3-PUPS (Sec. 4: no gravity, no external loads).

They are the warm start of every solve and an independent oracle for the tests. Each function takes
``rho`` or ``x`` of shape (3,) (use ``jax.vmap`` for batches) and the cable length ``L``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

SQRT3 = 3.0**0.5
PHI = 5.0 * jnp.pi / 6.0  # rotation of the effector relative to the base (Eq. 1 with epsilon = 3)


def effector_points(L: jax.Array) -> jax.Array:
    """Positions s'_i of the nodes C_i in the effector frame (Eq. 19), rows i; also a_i (Sec. 4.1)."""
    return jnp.array([[-0.5, -SQRT3 / 6.0, 0.0], [0.5, -SQRT3 / 6.0, 0.0], [0.0, SQRT3 / 3.0, 0.0]]) * L


def rotation(phi: float = PHI) -> jax.Array:
    """Rotation Q_e of the effector about Z (Eq. 21)."""
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def S1(rho: jax.Array, L: jax.Array) -> jax.Array:
    """S_1 (Eq. 25): positive inside the theoretical actuator workspace, zero on its boundary."""
    r2 = rho**2
    return (
        (2 + SQRT3) * L**2 * jnp.sum(r2)
        - jnp.sum(r2**2)
        + r2[0] * r2[1]
        + r2[0] * r2[2]
        + r2[1] * r2[2]
        - (7 + 4 * SQRT3) * L**4
    )


def direct(rho: jax.Array, L: jax.Array) -> jax.Array:
    """Effector position x(rho), the z > 0 solution of the direct static problem (Eqs. 22-24)."""
    r2 = rho**2
    x = SQRT3 / (6 * L) * (r2[0] + (1 - SQRT3) * r2[1] + (SQRT3 - 2) * r2[2])
    y = (2 * SQRT3 - 3) / (6 * L) * (r2[0] + (1 + SQRT3) * r2[1] - (2 + SQRT3) * r2[2])
    z = jnp.sqrt(3 * (2 - SQRT3) * S1(rho, L)) / (3 * L)
    return jnp.stack([x, y, z])


def inverse(x: jax.Array, L: jax.Array) -> jax.Array:
    """Actuator lengths rho(x) of the inverse static problem (Eqs. 26-28)."""
    X, Y, Z = x[0], x[1], x[2]
    return jnp.sqrt(
        jnp.stack(
            [
                (X + (2 * SQRT3 + 3) / 6 * L) ** 2 + (Y + SQRT3 / 6 * L) ** 2 + Z**2,
                (X - (SQRT3 + 3) / 6 * L) ** 2 + (Y + (SQRT3 + 3) / 6 * L) ** 2 + Z**2,
                (X - SQRT3 / 6 * L) ** 2 + (Y - (2 * SQRT3 + 3) / 6 * L) ** 2 + Z**2,
            ]
        )
    )


def jacobian_direct(rho: jax.Array, L: jax.Array) -> jax.Array:
    """J_D = dx/drho (Eqs. 29-30), by forward differentiation of Eqs. 22-24."""
    return jax.jacfwd(direct)(rho, L)


def jacobian_inverse(x: jax.Array, L: jax.Array) -> jax.Array:
    """J_I = drho/dx (Eqs. 32-33), by forward differentiation of Eqs. 26-28."""
    return jax.jacfwd(inverse)(x, L)


def det_A(rho: jax.Array, L: jax.Array) -> jax.Array:
    """det A = 27 (sqrt3 - 1) L^3 sqrt(S1) (Eq. 35): actuator-space singularity (i)."""
    return 27 * (SQRT3 - 1) * L**3 * jnp.sqrt(S1(rho, L))


def det_B(rho: jax.Array, L: jax.Array) -> jax.Array:
    """det B = 54 sqrt2 (2 - sqrt3) L^2 rho1 rho2 rho3 (Eq. 36): singularities (ii)-(iv)."""
    return 54 * 2**0.5 * (2 - SQRT3) * L**2 * jnp.prod(rho)


def det_C(x: jax.Array, L: jax.Array) -> jax.Array:
    """det C = P1 P2 P3 (Eq. 37), P_i the right-hand sides of Eqs. 26-28."""
    return jnp.prod(inverse(x, L))


def det_D(x: jax.Array, L: jax.Array) -> jax.Array:
    """det D = 27/2 (2 sqrt3 + 3) L^2 z (Eq. 38): Cartesian singularity (i), z = 0."""
    return 13.5 * (2 * SQRT3 + 3) * L**2 * x[2]


def actuator_force(rho: jax.Array, K: jax.Array) -> jax.Array:
    """Compressive actuator forces f_rho_i = K rho_i (Eq. 39)."""
    return K * rho


def cable_tension(K: jax.Array, L: jax.Array) -> jax.Array:
    """Cable tension f_c = sqrt(3) K L / 3, the same in all three cables (Eq. 40)."""
    return jnp.full(3, SQRT3 * K * L / 3.0)
