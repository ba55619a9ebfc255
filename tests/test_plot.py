"""plot.mechanism_3d draws the equilibrium it is given: nodes at its coordinates, the members between the right
nodes (checked against the inputs and the constraints: legs of length rho_i, cables of length L, a tripod that
is a regular tetrahedron on C1C2C3), cable colours following the tensions on the colour bar's scale."""

import jax
import matplotlib.pyplot as plt
import numpy as np
import pytest

import tensejax as tj
from tensejax import plot


@pytest.fixture(scope="module")
def loaded():
    """Gravity makes the three cable tensions differ; K = 2 checks the normalisation by K."""
    params = tj.Params(K=2.0, m=0.04 / 9.81)
    eq = tj.solve(np.array([2.0, 2.3, 2.6]), params)
    assert int(eq.status) == tj.Status.CONVERGED
    return eq, params


def test_mechanism_3d(loaded):
    eq, params = loaded
    fig = plot.mechanism_3d(eq, params=params)
    ax, bar = fig.axes
    artists = {line.get_gid(): line for line in ax.get_lines()}
    lines = {gid: np.array(line.get_data_3d()).T for gid, line in artists.items()}
    a, c = np.asarray(eq.nodes["A"]), np.asarray(eq.nodes["C"])
    np.testing.assert_allclose(lines["nodes A"], a)
    np.testing.assert_allclose(lines["nodes C"], c)
    np.testing.assert_allclose(lines["nodes A"][:, 2], 0.0, atol=1e-12)  # base nodes on their joints in z = 0
    rho, L = np.array([2.0, 2.3, 2.6]), params.L
    for i, j in ((0, 1), (1, 2), (2, 0)):
        n = i + 1
        np.testing.assert_allclose(lines[f"leg {n}"], [a[i], c[i]])
        np.testing.assert_allclose(np.linalg.norm(np.diff(lines[f"leg {n}"], axis=0)), rho[i], rtol=1e-10)
        np.testing.assert_allclose(lines[f"cable {n}"], [c[i], c[j]])
        np.testing.assert_allclose(np.linalg.norm(np.diff(lines[f"cable {n}"], axis=0)), L, rtol=1e-8)  # Eq. 10
        np.testing.assert_allclose(lines[f"base spring {n}"], [a[i], a[j]])
        np.testing.assert_allclose(lines[f"transversal spring {n}"], [a[j], c[i]])
        np.testing.assert_allclose(np.linalg.norm(np.diff(lines[f"tripod {n}"], axis=0)), L, rtol=1e-8)
    apex = lines["apex T"][0]
    assert apex[2] > c[:, 2].max()  # the tetrahedron stands on C1C2C3, away from the base
    # colours: viridis on the colour bar's range, from 0 (slack) to the largest tension, normalised by K
    t = np.asarray(eq.cable_tension) / params.K
    assert len(set(np.round(t, 6))) == 3
    np.testing.assert_allclose(bar.get_ylim(), (0.0, t.max()))
    for n in (1, 2, 3):
        np.testing.assert_allclose(artists[f"cable {n}"].get_color(), plt.cm.viridis(t[n - 1] / t.max()), atol=1e-12)
    plt.close(fig)


def test_mechanism_3d_wants_one_point(loaded):
    eq, params = loaded
    with pytest.raises(ValueError, match="one equilibrium"):
        plot.mechanism_3d(jax.tree.map(lambda v: np.asarray(v)[None], eq), params=params)
