"""Closed forms of the unloaded 3-PUPS (Sec. 4) against the geometry they are derived from."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tensejax import closed

L = 0.5**0.5
SQRT3 = 3.0**0.5
direct = jax.jit(jax.vmap(closed.direct, (0, None)))
inverse = jax.jit(jax.vmap(closed.inverse, (0, None)))


@pytest.fixture(scope="module")
def poses():
    """Random effector positions above the base (the z > 0 branch of Eq. 24)."""
    rng = np.random.default_rng(1)
    return jnp.array(np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200), rng.uniform(0.3, 3, 200)]))


@pytest.fixture(scope="module")
def rhos():
    """Random actuator lengths in [1, 3]^3 kept where S1 > 0 (inside the theoretical workspace)."""
    rng = np.random.default_rng(2)
    rho = rng.uniform(1.0, 3.0, (2000, 3))
    rho = rho[np.asarray(jax.vmap(closed.S1, (0, None))(rho, L)) > 0][:200]
    assert len(rho) == 200
    return jnp.array(rho)


def test_rotation_is_eq_21_with_phi_5pi_6():
    c, s = np.cos(5 * np.pi / 6), np.sin(5 * np.pi / 6)
    np.testing.assert_allclose(closed.rotation(), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)


def test_round_trips(poses, rhos):
    # 1e-12: a few ulps of sums of squares of O(10) terms
    np.testing.assert_allclose(direct(inverse(poses, L), L), poses, atol=1e-12)
    np.testing.assert_allclose(inverse(direct(rhos, L), L), rhos, atol=1e-12)


def test_direct_solves_the_sphere_equations_eq_20(rhos):
    """|x - a_i + Q_e s'_i| = rho_i with a_i = s'_i (Sec. 4.1), phi = 5 pi / 6."""
    x = direct(rhos, L)
    s = np.asarray(closed.effector_points(L))
    c, sn = np.cos(5 * np.pi / 6), np.sin(5 * np.pi / 6)
    Q = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
    arms = np.asarray(x)[:, None, :] - s[None] + (s @ Q.T)[None]
    np.testing.assert_allclose(np.linalg.norm(arms, axis=-1), rhos, atol=1e-12)
    assert np.all(np.asarray(x)[:, 2] > 0)
    # the triangle A1A2A3 is congruent to C1C2C3: sides of length L
    np.testing.assert_allclose(np.linalg.norm(s - np.roll(s, -1, axis=0), axis=1), L, rtol=1e-15)


def test_jacobians(rhos):
    """J_D (jacfwd of Eqs. 22-24) equals inv(J_I) and central differences of Eqs. 22-24."""
    rho = rhos[:20]
    x = direct(rho, L)
    JD = jax.vmap(closed.jacobian_direct, (0, None))(rho, L)
    JI = jax.vmap(closed.jacobian_inverse, (0, None))(x, L)
    np.testing.assert_allclose(JD @ JI, np.broadcast_to(np.eye(3), JD.shape), atol=1e-12)
    eps = 1e-6  # central differences: truncation ~ eps^2, rounding ~ 1e-16 / eps
    fd = np.stack([(direct(rho + eps * e, L) - direct(rho - eps * e, L)) / (2 * eps) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(JD, fd, rtol=1e-7, atol=1e-8)


def test_determinants(rhos):
    """Eq. 31 gives J_D = A^-1 B, so det J_D = det B / det A (Eqs. 35-36) holds exactly.

    Eq. 34 gives J_I = C^-1 D, but the paper's det C (Eq. 37) and det D (Eq. 38) come from
    decompositions scaled differently: det J_I = det D / (27 det C). Only their zeros (the
    singularities) are meaningful, and those agree.
    """
    rho = rhos[:20]
    x = direct(rho, L)
    JD = jax.vmap(closed.jacobian_direct, (0, None))(rho, L)
    JI = jax.vmap(closed.jacobian_inverse, (0, None))(x, L)
    det_a = jax.vmap(closed.det_A, (0, None))(rho, L)
    det_b = jax.vmap(closed.det_B, (0, None))(rho, L)
    det_c = jax.vmap(closed.det_C, (0, None))(x, L)
    det_d = jax.vmap(closed.det_D, (0, None))(x, L)
    np.testing.assert_allclose(np.linalg.det(JD), det_b / det_a, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.det(JI), det_d / (27 * det_c), rtol=1e-12)
    np.testing.assert_allclose(det_c, np.prod(rho, axis=1), rtol=1e-12)  # P_i = rho_i (Eqs. 26-28)


@pytest.mark.parametrize("i", [0, 1, 2])
def test_singular_configurations_ii_to_iv(i):
    """rho_i = 0, the other two sqrt(2)/2 (1 + sqrt3) L: S1 = 0, z = 0, P_i = 0 at the listed x."""
    rho = np.full(3, 2**0.5 / 2 * (1 + SQRT3) * L)
    rho[i] = 0.0
    listed = np.array(
        [
            [-(2 * SQRT3 + 3) / 6 * L, -SQRT3 / 6 * L, 0.0],
            [(SQRT3 + 3) / 6 * L, -(SQRT3 + 3) / 6 * L, 0.0],
            [SQRT3 / 6 * L, (2 * SQRT3 + 3) / 6 * L, 0.0],
        ]
    )[i]
    assert abs(float(closed.S1(jnp.array(rho), L))) < 1e-13 * L**4 * 100
    np.testing.assert_allclose(closed.direct(jnp.array(rho), L)[:2], listed[:2], atol=1e-14)
    assert float(closed.direct(jnp.array(rho), L)[2]) < 1e-6  # sqrt of a rounding-level S1
    np.testing.assert_allclose(closed.inverse(jnp.array(listed), L), rho, atol=1e-7)  # sqrt of ~1e-16
    assert float(closed.det_B(jnp.array(rho), L)) == 0.0
    assert abs(float(closed.det_C(jnp.array(listed), L))) < 1e-6


def test_workspace_boundary_s1_zero_is_z_zero(poses):
    """Singularity (i): actuator lengths of a pose with z = 0 (Eqs. 26-28) give S1 = 0, and Eq. 24
    recovers z from S1 elsewhere."""
    flat = poses.at[:, 2].set(0.0)
    s1 = jax.vmap(closed.S1, (0, None))(inverse(flat, L), L)
    assert np.max(np.abs(s1)) < 1e-11
    S1_in = jax.vmap(closed.S1, (0, None))(inverse(poses, L), L)
    np.testing.assert_allclose(
        np.asarray(poses)[:, 2], np.sqrt(3 * (2 - SQRT3) * np.asarray(S1_in)) / (3 * L), rtol=1e-10
    )
