"""Closed forms of the unloaded 3-PUPS (Sec. 4: no gravity, no external loads).

They are the warm start of every solve and an independent oracle for the tests. Each function takes
``rho`` or ``x`` of shape (3,) (use ``jax.vmap`` for batches) and the cable length ``L``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

SQRT3 = 3.0**0.5
HOME = (0.0, 0.0, 2.0)  # the home pose, on the mechanism's axis of symmetry
PHI = 5.0 * jnp.pi / 6.0  # rotation of the effector relative to the base (Eq. 1 with epsilon = 3)


def actuator_axes(alpha: jax.Array, beta: jax.Array) -> jax.Array:
    """Unit vectors e_i along the actuators from XZ Euler angles (Eq. 3), shape (3, 3); the
    model's coordinates (:mod:`tensejax.models.pups3`) and the inverted mechanism's (Eq. 42) alike."""
    return jnp.stack([-jnp.sin(beta), jnp.cos(alpha) * jnp.cos(beta), jnp.sin(alpha) * jnp.cos(beta)], axis=-1)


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


# --- Sec. 4.8: the inverted mechanism in minimal coordinates (Eqs. 41-53) --------------------------


def minimal_nodes(qm: jax.Array, rho: jax.Array, L: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Nodes of the inverted mechanism: C_i fixed at c_im (Eq. 44), A_i = c_im + rho_i e_im (Eq. 43),
    with e_im from qm = [alpha_1m, beta_1m, ..., beta_3m] (Eqs. 41-42, the same form as Eq. 3)."""
    c = effector_points(L)
    return c + rho[:, None] * actuator_axes(qm[0::2], qm[1::2]), c


def minimal_energy(qm: jax.Array, rho: jax.Array, K: jax.Array, L: jax.Array) -> jax.Array:
    """U of Eq. 11 with g = 0 in the minimal coordinates qm (Eq. 41): no constraint is left, the
    cables being the fixed base of the inverted mechanism."""
    a, c = minimal_nodes(qm, rho, L)
    a_next = jnp.roll(a, -1, axis=0)
    return 0.5 * K * (SQRT3 / 3 * jnp.sum((a_next - a) ** 2) + jnp.sum((c - a_next) ** 2))


def minimal_q(rho: jax.Array, L: jax.Array) -> jax.Array:
    """qm of the closed-form equilibrium (Sec. 4.1) seen from the effector: the base triangle is the
    effector triangle translated by -x and turned by Q_e^T, a_im = Q_e^T (s'_i - x)."""
    a = (effector_points(L) - direct(rho, L)) @ rotation()
    e = (a - effector_points(L)) / rho[:, None]
    beta = -jnp.arcsin(jnp.clip(e[:, 0], -1.0, 1.0))
    alpha = jnp.arctan2(e[:, 2], e[:, 1])
    return jnp.stack([alpha, beta], axis=1).reshape(-1)


def N(rho: jax.Array, L: jax.Array) -> jax.Array:
    """N_1 ... N_11 (Eqs. 54-64), shape (11,).

    N_3 (Eq. 56) is garbled in the available text of the paper; the expression used here was
    reconstructed exactly from the numerical det H_3 (see ``det_H``) and agrees with every legible
    term of Eq. 56:
    N_3 = L^6 + [4(1+sqrt3) r1^2 + (sqrt3-2)(r2^2+r3^2)] L^4 + [(13-10sqrt3) r1^4 + (7-4sqrt3)(r2^4+r3^4)
    + (40sqrt3-73) r1^2 r2^2 + (10sqrt3-19) r1^2 r3^2 + (4sqrt3-7) r2^2 r3^2] L^2
    - 3/2 (4sqrt3-7) [2 r1^2 - (1+sqrt3) r2^2 + (sqrt3-1) r3^2]^2 r1^2.
    """
    r1, r2, r3 = rho
    p1, p2, p3 = rho**2
    base = (4 - 2 * SQRT3) * p1 + (1 - SQRT3) * p2 + (3 * SQRT3 - 5) * p3
    n1 = (2 * L + (2 * SQRT3 - 6) * r1) * L + base
    n2 = (2 * L - (2 * SQRT3 - 6) * r1) * L + base
    n3 = (
        L**6
        + (4 * (1 + SQRT3) * p1 + (SQRT3 - 2) * (p2 + p3)) * L**4
        + (
            (13 - 10 * SQRT3) * p1**2
            + (7 - 4 * SQRT3) * (p2**2 + p3**2)
            + (40 * SQRT3 - 73) * p1 * p2
            + (10 * SQRT3 - 19) * p1 * p3
            + (4 * SQRT3 - 7) * p2 * p3
        )
        * L**2
        - 1.5 * (4 * SQRT3 - 7) * (2 * p1 - (1 + SQRT3) * p2 + (SQRT3 - 1) * p3) ** 2 * p1
    )
    n4 = (SQRT3 - 2) * (p1 + p2) + (4 * SQRT3 - 8) * r1 * r2 + L**2
    n5 = (SQRT3 - 2) * (p1 + p2) - (4 * SQRT3 - 8) * r1 * r2 + L**2
    mid = (5 - 3 * SQRT3) * p1 + (2 - SQRT3) * p2 + (4 * SQRT3 - 7) * p3
    n6 = mid + (L + (4 * SQRT3 - 6) * r2) * L
    n7 = mid + (L - (4 * SQRT3 - 6) * r2) * L
    n8 = (
        L**4
        + (SQRT3 - 2) * L**2 * (p1 + p2 + p3)
        - (4 * SQRT3 - 7) * (p1**2 + p2**2 + p3**2 - p1 * p2 - p1 * p3 - p2 * p3)
    )
    n9 = L**2 + (7 * SQRT3 - 12) * p1 + (2 * SQRT3 - 3) * p2
    tail = L**2 + (SQRT3 - 1) * p1 - p2 + (2 - SQRT3) * p3
    n10 = tail - 2 * SQRT3 * L * r3
    n11 = tail + 2 * SQRT3 * L * r3
    return jnp.stack([n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11])


def det_H(rho: jax.Array, K: jax.Array, L: jax.Array) -> jax.Array:
    """Leading principal minors det H_1 ... det H_6 of the Hessian of U in qm (Eqs. 48-53), shape (6,).
    All positive inside the workspace (Eq. 47) when the signs of Eq. 65 hold."""
    n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = N(rho, L)
    n12 = n1 * n2
    return jnp.stack(
        [
            -(2 * SQRT3 + 3) * K * n12 / (36 * L**2),
            -(2 + SQRT3) * K**2 * rho[0] ** 2 * n12 / (18 * L**2),
            (7 * SQRT3 + 12) * K**3 * n12 * n3 / (1296 * L**4),
            -(362 + 209 * SQRT3) * K**4 * n12 * n4 * n5 * n6 * n7 / (3456 * L**4),
            -(6393 + 3691 * SQRT3) * K**5 * n12 * n6 * n7 * n8 * n9 / (10368 * L**4),
            (1351 + 780 * SQRT3) * K**6 * n12 * n6 * n7 * n8 * n10 * n11 / (13824 * L**4),
        ]
    )
