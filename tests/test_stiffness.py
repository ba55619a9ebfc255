"""Exact stiffness (Sec. 3.4) against independent truth: finite differences of loaded solves, the
mechanism's three-fold symmetry, the vertical-actuator limit, and finite-difference gradients.

Every library call uses a batch of ROWS points (params and loads batched per row) so that the
solver compiles once for the whole file.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tensejax import Params, Status, cli, closed, jit
from tensejax import stiffness as st

import helpers

ROWS = 6
L0 = 0.5**0.5
MG = 0.02  # m g = 0.02 K: a gravity load the mechanism carries at rho = [2, 2, 2]


def batch(rho, K=1.0, L=L0, m=0.0, tripod=None):
    """ROWS-point arguments (rho (6, 3), Params of (6,) leaves, tripod (6, 3))."""
    rho = jnp.broadcast_to(jnp.asarray(rho, dtype=float), (ROWS, 3))
    leaf = lambda v: jnp.broadcast_to(jnp.asarray(v, dtype=float), (ROWS,))  # noqa: E731
    params = Params(K=leaf(K), L=leaf(L), m=leaf(m), g=leaf(9.81), Lp=leaf(1.0), base_ratio=leaf(3**0.5 / 3))
    tripod = jnp.zeros((ROWS, 3)) if tripod is None else jnp.broadcast_to(jnp.asarray(tripod, float), (ROWS, 3))
    return rho, params, tripod


def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


# rows: [2,2,2] at three df; a generic rho; gravity; a tripod force
RHO = np.array([[2.0, 2.0, 2.0]] * 3 + [[1.8, 2.3, 2.1], [2.0, 2.0, 2.0], [2.1, 1.9, 2.2]])
DF = np.array([1e-6, 1e-3, 5e-4, 1e-6, 1e-6, 1e-6])
MASS = np.array([0, 0, 0, 0, MG / 9.81, 0])
TRIPOD = np.array([[0.0, 0.0, 0.0]] * 5 + [[0.02, -0.01, -0.05]])


@pytest.fixture(scope="module")
def exact_and_fd():
    rho, params, tripod = batch(RHO, m=MASS, tripod=TRIPOD)
    comp = st.compliance(rho, params, tripod=tripod)
    fd = st.fd_stiffness(rho, params, tripod=tripod, df=DF)
    assert np.all(np.asarray(comp.status) == Status.CONVERGED)
    assert np.all(np.asarray(fd.status) == Status.CONVERGED)
    return np.asarray(comp.full), np.asarray(fd.full), comp


def test_exact_equals_finite_differences_as_df_goes_to_zero(exact_and_fd):
    exact, fd, _ = exact_and_fd
    err = np.max(np.abs(fd - exact), axis=(1, 2)) / np.max(np.abs(exact), axis=(1, 2))
    # df = 1e-6 (unloaded, generic, gravity, tripod load): central differences err O(df^2) ~ 1e-12,
    # plus solver round-off ~ 1e-10 / df; the acceptance bound is 1e-6
    assert np.all(err[DF == 1e-6] <= 1e-6), err
    # central differences converge at second order: halving df divides the error by ~4
    assert 3.5 < err[1] / err[2] < 4.5, err[1:3]


def test_compliance_is_symmetric_positive_semidefinite(exact_and_fd):
    exact, _, comp = exact_and_fd
    scale = np.max(np.abs(exact))
    assert np.allclose(exact, np.swapaxes(exact, 1, 2), atol=1e-12 * scale)
    # the full 9x9 has rank 6: three cable constraints (Eq. 10) fix three node combinations
    eig = np.linalg.eigvalsh(exact)
    assert np.all(eig >= -1e-10 * scale)
    assert np.all(np.sum(eig > 1e-8 * scale, axis=1) == 6)
    blocks = np.asarray(comp.blocks)
    assert np.all(np.linalg.eigvalsh(blocks) > 0)  # each node moves under any force at a generic point


def test_node_maps_are_the_map_of_c1_rotated_by_120_degrees():
    # C_{i+1} at R x responds as C_i at x, rotated: C_{i+1,i+1}(R x) = R C_ii(x) R^T, R = Rz(120 deg)
    x = np.array([[0.3, -0.2, 2.0], [-0.4, 0.5, 1.6]])
    points = np.concatenate([x @ rot_z(120 * k).T for k in range(3)])
    rho = jax.vmap(closed.inverse, in_axes=(0, None))(jnp.asarray(points), L0)
    comp = st.compliance(*batch(rho)[:2])
    blocks = np.asarray(comp.blocks).reshape(3, 2, 3, 3, 3)  # rotation k, point, node, 3, 3
    for k in (1, 2):
        R = rot_z(120 * k)
        for node in range(3):
            rotated = R @ blocks[0, :, node] @ R.T
            assert np.allclose(blocks[k, :, (node + k) % 3], rotated, rtol=1e-8, atol=1e-10)


def test_z_stiffness_is_infinite_where_the_actuator_is_vertical():
    # rows: C1, C2, C3 vertical at z = 2, then C1 at distances h = 0.04, 0.02, 0.01 from that point
    xy = [np.asarray(st.vertical_actuator_xy(i, L0)) for i in (1, 2, 3)]
    xy += [xy[0] + [h, 0.0] for h in (0.04, 0.02, 0.01)]
    points = np.concatenate([np.array(xy), np.full((ROWS, 1), 2.0)], axis=1)
    rho = jax.vmap(closed.inverse, in_axes=(0, None))(jnp.asarray(points), L0)
    comp = st.compliance(*batch(rho)[:2])
    nodes = np.asarray(comp.equilibrium.nodes["C"] - comp.equilibrium.nodes["A"])
    for i in range(3):
        assert np.allclose(nodes[i, i, :2], 0.0, atol=1e-9)  # A_iC_i is parallel to Z there
    node = np.array([0, 1, 2, 0, 0, 0])
    czz = np.asarray(comp.blocks)[np.arange(ROWS), node, 2, 2]
    cxx = np.asarray(comp.blocks)[np.arange(ROWS), node, 0, 0]
    assert np.all(np.abs(czz[:3]) <= 1e-10 * cxx[:3])
    # C_zz ~ h^2 near the point: halving h quarters it (within 10 %, the h^3 term)
    assert np.allclose(czz[3:5] / czz[4:6], 4.0, rtol=0.1)


def test_gradients_of_stiffness_agree_with_finite_differences():
    # absolute stiffness K * K_{Ci,a} (the normalised one does not depend on K without gravity),
    # at an equilibrium under gravity; derivatives through the equilibrium, J and G
    rho0, v, h = np.array([1.9, 2.2, 2.05]), np.array([0.6, -0.48, 0.64]), 1e-5
    weights = np.arange(1.0, 10.0).reshape(3, 3)

    def f(rho, K, L):
        comp = st.compliance(rho[None], Params(K=K, L=L, m=MG / 9.81))
        return jnp.sum(weights * K * st.axis_stiffness(comp, K)[0])

    g_rho, g_K, g_L = jit(jax.grad(f, argnums=(0, 1, 2)))(jnp.asarray(rho0), 1.0, L0)

    def values(pts):  # (6, 3): distance along v from rho0, K, L
        rho, params, _ = batch(rho0 + pts[:, :1] * v, K=pts[:, 1], L=pts[:, 2], m=MG / 9.81)
        comp = st.compliance(rho, params)
        K = np.asarray(params.K)[:, None, None]
        return np.sum(weights * K * np.asarray(st.axis_stiffness(comp, params.K)), (1, 2))

    fd = helpers.central_differences(values, [0.0, 1.0, L0], h)  # d/d(rho.v), d/dK, d/dL
    # truncation O(h^2) ~ 1e-10 and round-off ~ 1e-13 / h: relative agreement 1e-6
    assert np.allclose([float(g_rho @ v), float(g_K), float(g_L)], fd, rtol=1e-6, atol=1e-8)


def test_principal_directions_at_the_papers_configuration(exact_and_fd):
    _, _, comp = exact_and_fd
    pr = st.principal(comp, 1.0)
    blocks = np.asarray(comp.blocks[0])
    e = np.asarray(pr.directions[0])
    # orthonormal eigenvectors with stiffness 1 / (K e^T C e), largest first
    assert np.allclose(e @ np.swapaxes(e, 1, 2), np.eye(3), atol=1e-12)
    k = 1.0 / np.einsum("nki,nij,nkj->nk", e, blocks, e)
    assert np.allclose(pr.stiffness[0], k) and np.all(np.diff(k, axis=1) < 0)
    assert np.allclose(st.direction_stiffness(blocks[:, None], e, 1.0), k)
    # the Fig. 7 observation: e_max is close to the actuator axis (the same for all three nodes)
    assert np.all(np.asarray(pr.actuator_angle[0]) < 10.0)
    assert np.allclose(pr.actuator_angle[0], pr.actuator_angle[0, 0])


def test_sphere_stiffness_compiles_once():
    """Fig. 7's sphere of directions at another configuration runs the programs of the first: nothing
    traced or compiled (the principal directions' Jacobi rotations are one program per block count); the
    stiffness along each principal direction is the sphere's quadratic form there."""
    st.sphere_stiffness([2.0, 2.0, 2.0], n=8)
    sphere, events = helpers.compiled_by(st.sphere_stiffness, [2.1, 2.0, 1.9], n=8)
    assert events == [], events
    k = st.direction_stiffness(sphere.compliance.blocks[0], sphere.principal.directions, 1.0)
    np.testing.assert_allclose(k, sphere.principal.stiffness, rtol=1e-12)


def test_cli_stiffness_json_and_exit_codes(capsys):
    assert cli.run(["stiffness", "--rho", "2", "2", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "exact" and d["status"] == "converged"
    C = np.array(d["compliance"])
    assert C.shape == (3, 3, 3) and np.allclose(d["axis_stiffness"], 1.0 / np.diagonal(C, axis1=1, axis2=2))
    assert [np.shape(p["directions"]) for p in d["principal"]] == [(3, 3)] * 3
    assert cli.run(["stiffness", "--rho", "0.1", "2", "2"]) == cli.EXIT_NO_EQUILIBRIUM
    assert cli.run(["stiffness", "--rho", "2", "2"]) == 2
    assert cli.run(["map", "stiffness", "--node", "4"]) == 2


def test_cli_map_stiffness_masks_the_workspace(tmp_path, capsys):
    out = tmp_path / "map.json"
    argv = ["map", "stiffness", "--n", "9", "--rho-min", "1.8", "--json", str(out), "--plot", str(tmp_path / "f.png")]
    assert cli.run(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    m = json.loads(out.read_text())
    rho = np.array(m["rho"], dtype=float)
    inside = np.array(m["inside"])
    stiff = np.array(m["stiffness"], dtype=float)
    assert summary["points_inside"] == inside.sum() > 0 and (tmp_path / "f.png").stat().st_size > 0
    # inside: every rho in range and a finite stiffness; outside: NaN (null in JSON)
    assert np.all((rho[inside] >= 1.8 - 1e-12) & (rho[inside] <= 3.0 + 1e-12))
    assert np.all(np.isfinite(stiff[inside])) and np.all(np.isnan(stiff[~inside]))
    # without loads the inverse statics is the closed form (Eqs. 26-28)
    X, Y = np.meshgrid(m["x"], m["y"])
    pts = np.stack([X, Y, np.full_like(X, 2.0)], -1)[inside]
    assert np.allclose(rho[inside], jax.vmap(closed.inverse, in_axes=(0, None))(jnp.asarray(pts), L0), atol=1e-9)
