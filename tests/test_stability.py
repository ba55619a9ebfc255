"""Stability (Sec. 4.8): Eq. 65 signs, Eqs. 48-53 vs the numerical Hessian in the minimal coordinates
(Eqs. 41-44), the stability map over the actuator workspace, and the approach to singularity (i)."""

import jax
import jax.numpy as jnp
import numpy as np

from tensejax import Status, closed
from tensejax import stability as st
from tensejax.workspace import Range

L = 0.5**0.5


def inside_points(n, seed):
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        Lr = rng.uniform(0.4, 1.2)
        rho = rng.uniform(0.6, 4.0, 3)
        if closed.S1(jnp.asarray(rho), Lr) > 0.05:
            pts.append((rho, Lr, rng.uniform(0.5, 2.0)))
    return pts


def test_eq65_signs_at_rho_2():
    # the paper's table (Eq. 65) is the independent truth
    assert tuple(st.sign_table([2.0, 2.0, 2.0], L)) == (-1, 1, -1, -1, 1, 1, -1, -1, 1, -1, 1)
    assert st.EQ65_SIGNS == (-1, 1, -1, -1, 1, 1, -1, -1, 1, -1, 1)


def test_closed_form_is_a_critical_point_in_minimal_coordinates():
    for rho, Lr, K in inside_points(5, 1):
        g = jax.grad(closed.minimal_energy)(closed.minimal_q(jnp.asarray(rho), Lr), jnp.asarray(rho), K, Lr)
        assert np.max(np.abs(g)) < 1e-12 * K * max(rho) ** 2  # Eq. 45, round-off only


def test_det_H_closed_forms_match_numeric_leading_minors():
    # Eqs. 48-53 (N_3 reconstructed) vs det of the leading blocks of jax.hessian of U(qm): both in float64,
    # products of <= 6 entries of size ~K rho^2, so agreement to ~1e-10 relative; 1e-8 leaves margin.
    for rho, Lr, K in inside_points(12, 2):
        numeric = np.asarray(st.leading_minors(st.minimal_hessian(rho, K, Lr)))
        closed_form = np.asarray(closed.det_H(jnp.asarray(rho), K, Lr))
        np.testing.assert_allclose(closed_form, numeric, rtol=1e-8)
        assert np.all(numeric > 0)  # Eq. 47 inside the workspace


def test_stability_map_is_stable_inside_and_empty_outside():
    m = st.stability_map(Range(L, 1.0, 3.0), n=5)
    inside = np.isfinite(m["min_eig"])
    assert 0 < inside.sum() < inside.size
    assert np.all(m["min_eig"][inside] > 0) and m["minimum"] > 0
    assert np.all(m["classes"][inside] == st.Stability.STABLE)
    assert np.all(m["status"][inside] == Status.CONVERGED)
    assert np.all(m["status"][~inside] == Status.OUTSIDE_WORKSPACE)


def test_approach_to_singularity_i():
    # toward S1 = 0 (z = 0): J_D grows like S1^(-1/2) since dz/drho = d sqrt(S1)/drho (Eq. 24) while its
    # smallest singular value stays finite; the KKT matrix and the reduced Hessian lose their smallest
    # eigenvalue like S1 (the planar configuration has a zero-energy out-of-plane motion, Sec. 4.4 (i)).
    path = st.boundary_path(np.array([2.0, 2.0, 2.0]), np.array([1.0, 1.0, -1.0]) / 3**0.5, L, m=8, closest=1e-6)
    a = st.singularity_approach(path)
    assert np.all(a["status"] == Status.CONVERGED)
    assert np.all(np.diff(a["S1"]) < 0)
    scaled = a["JD_norm"] * np.sqrt(a["S1"])
    assert abs(scaled[-1] / scaled[-2] - 1) < 0.01
    assert a["JD_sigma_min"][-1] > 0.1
    ratio = a["min_eig"] / a["S1"]
    assert abs(ratio[-1] / ratio[-2] - 1) < 0.01
    assert a["kkt_sigma_min"][-1] < 1e-4 * a["kkt_sigma_min"][0]


def test_classify():
    codes = st.classify(np.array([0.5, 1e-9, -0.2, np.nan]), K=1.0)
    assert list(codes) == [
        st.Stability.STABLE,
        st.Stability.NEUTRAL,
        st.Stability.UNSTABLE,
        st.Stability.NO_EQUILIBRIUM,
    ]
