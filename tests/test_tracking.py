"""One equilibrium at a time: solves that start from a previous equilibrium (``start=``) and tracking along a path
of inputs (``tj.track``, ``tensegrity.track``), against separate solves of every point, central differences of
fresh tracks, and the fold where a path leaves the workspace of stable equilibria."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tensejax as tj
from tensejax import Status, tensegrity

P = tj.Params(m=0.002)
PATH = 2.0 + 1e-2 * np.arange(25)[:, None] * np.array([1.0, -0.5, 0.25])


def test_track_equals_separate_solves():
    """Every point of a tracked loaded path (and of two paths in one batch) is the separate solve's equilibrium,
    to 1e-9; ``solve(start=previous)`` is a fresh solve's."""
    sep = tj.solve(PATH, P)
    tr = tj.track(PATH, P)
    assert tr.x.shape == (25, 3) and np.all(np.asarray(tr.status) == Status.CONVERGED)
    for field in ("x", "q", "lam", "rho", "cable_tension", "actuator_force"):
        np.testing.assert_allclose(np.asarray(getattr(tr, field)), np.asarray(getattr(sep, field)), atol=1e-9)
    both = tj.track(np.stack([PATH, PATH[::-1]]), P)
    np.testing.assert_allclose(np.asarray(both.x[1]), np.asarray(sep.x[::-1]), atol=1e-9)
    e = tj.solve(PATH[3], P, start=tj.solve(PATH[2], P))
    assert int(e.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(e.x), np.asarray(sep.x[3]), atol=1e-12)
    one = tj.track(PATH[:1], P)
    np.testing.assert_allclose(np.asarray(one.x), np.asarray(sep.x[:1]), atol=1e-15)
    from_given = tj.track(PATH[1:], P, start=tj.solve(PATH[0], P))
    np.testing.assert_allclose(np.asarray(from_given.x), np.asarray(sep.x[1:]), atol=1e-9)


def test_track_stops_at_the_fold():
    """Heavy actuators (m g = 0.49 K) shortened towards (1.2, 1.2, 1.2): separate solves fold from the 21st point
    on; the track converges on every point before it, to the separate solves' equilibria, and reports the fold
    there and on every later point (load factor 0: the path is not followed past it)."""
    p = tj.Params(m=0.05)
    path = np.linspace([2.0, 2.0, 2.0], [1.2, 1.2, 1.2], 30)
    sep, tr = tj.solve(path, p), tj.track(path, p)
    converged = np.asarray(sep.status) == Status.CONVERGED
    k = int(np.argmin(converged))
    assert k == 20 and not converged[k:].any()
    status = np.asarray(tr.status)
    assert np.all(status[:k] == Status.CONVERGED) and np.all(status[k:] == Status.FOLD)
    np.testing.assert_allclose(np.asarray(tr.x[:k]), np.asarray(sep.x[:k]), atol=1e-9)
    assert np.all(np.asarray(tr.load_factor[k + 1 :]) == 0.0) and 0 < float(tr.load_factor[k]) < 1
    with pytest.raises(ValueError, match="start must be a converged equilibrium"):
        tj.solve(path[k + 1], p, start=jax.tree.map(lambda a: a[k], tr))


def test_track_gradients_match_central_differences():
    """Directional derivatives (jax.jvp) through the whole track, of the path's last pose and of every cable
    tension, along K and along m, equal central differences of fresh tracks."""

    def response(km):
        e = tj.track(PATH, tj.Params(K=km[0], m=km[1]))
        return jnp.concatenate([e.x[-1], e.cable_tension.reshape(-1)])

    km = np.array([1.0, 0.002])
    for direction in np.eye(2):
        _, jvp = jax.jvp(response, (jnp.asarray(km),), (jnp.asarray(direction),))
        h = 1e-6
        fd = np.asarray(response(jnp.asarray(km + h * direction))) - np.asarray(
            response(jnp.asarray(km - h * direction))
        )
        np.testing.assert_allclose(np.asarray(jvp), fd / (2 * h), atol=1e-6)
        assert np.abs(np.asarray(jvp)).max() > 1e-2


def test_structure_track_and_start():
    """A described structure (the 3-PUPS as a file): the track of two inputs equals separate solves, and a solve
    from a previous equilibrium equals a fresh one."""
    t = tensegrity.prepare("pups3")
    path = {"rho1": 2.0 + 0.01 * np.arange(12), "rho2": 2.0 - 0.005 * np.arange(12)}
    tr, sep = tensegrity.track(t, path), tensegrity.solve(t, path)
    assert tr.nodes.shape == sep.nodes.shape and np.all(np.asarray(tr.status) == Status.CONVERGED)
    np.testing.assert_allclose(np.asarray(tr.nodes), np.asarray(sep.nodes), atol=1e-9)
    np.testing.assert_allclose(np.asarray(tr.member_force), np.asarray(sep.member_force), atol=1e-9)
    e = tensegrity.solve(t, {"rho1": 2.05}, start=tensegrity.solve(t, {"rho1": 2.0}))
    np.testing.assert_allclose(np.asarray(e.nodes), np.asarray(tensegrity.solve(t, {"rho1": 2.05}).nodes), atol=1e-12)
