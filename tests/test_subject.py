"""One front end for every model (tensejax.analyses.subject): a mechanism that tensejax does not ship, written as
a Model and a Subject in this file, goes through the same solve, compliance, modes and implicit derivatives as the
3-PUPS and the structures, and each agrees with its closed form.

The mechanism: a bead q in the plane on a taut cable of length ell from the origin (phi = |q|^2 - ell^2), pulled
by a zero-length spring of stiffness k towards the anchor u (the input) and loaded by a force f. Equilibrium:
k (q - u) - f + 2 lam q = 0 with |q| = ell, so q = ell w / |w| with w = k u + f, and 2 lam = |w| / ell - k (taut
where |w| > k ell); along the circle the stiffness is k + 2 lam = |w| / ell, so the compliance of the bead is
(ell / |w|) t t^T (t the unit tangent) and a mass m on it vibrates at omega^2 = |w| / (ell m).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tensejax import Options, Status
from tensejax.analyses import subject, vibrations
from tensejax.engine.batch import broadcast_leaves, broadcast_to
from tensejax.engine.model import Description, Kind, Model, dataless


class Params(NamedTuple):
    k: float = 1.0
    ell: float = 1.0


def energy(q, u, p, f):
    return 0.5 * p.k * jnp.sum((q - u) ** 2) - f @ q


def constraints(q, u, p):
    return jnp.array([q @ q - p.ell**2])


def warm_start(u, p):  # the unloaded equilibrium, exact: the bead on the ray of the anchor
    r = jnp.linalg.norm(u)
    return p.ell * u / r, r > p.ell


def describe(q, lam, u, p, force):
    stretch = jnp.linalg.norm(q - u)
    return Description(
        nodes=jnp.append(q, 0.0)[None],
        cable_tension=2.0 * lam * p.ell,
        spring_length=stretch[None],
        member_length=jnp.array([p.ell, stretch]),
        member_force=jnp.array([2.0 * lam[0] * p.ell, p.k * stretch]),
    )


MODEL = Model(
    Kind(
        name="bead",
        n_q=2,
        n_constraints=1,
        energy=dataless(energy),
        constraints=dataless(constraints),
        output=dataless(lambda q, u, p: q),
        warm_start=dataless(warm_start),
        inverse_warm_start=dataless(lambda x, p: (x, jnp.asarray(True))),
        reference=dataless(lambda p, f: (p, jnp.zeros_like(f))),
        describe=dataless(describe),
        admissible=dataless(lambda lam, force: jnp.where(jnp.all(lam > 0), Status.CONVERGED, Status.CABLE_SLACK)),
        nodes=dataless(lambda q, u: jnp.append(q, 0.0)[None]),
    )
)


class Bead(subject.Subject):
    model = MODEL

    def arguments(self, target, params, loads, inverse=False):
        u = jnp.asarray(target, dtype=float)
        f = jnp.asarray(loads, dtype=float)
        params = Params(*(jnp.asarray(v, dtype=float) for v in params))
        shape = jnp.broadcast_shapes(u.shape[:-1], f.shape[:-1], *(jnp.shape(v) for v in params))
        return broadcast_to(u, shape + (2,)), broadcast_leaves(params, shape, 0), broadcast_to(f, shape + (2,)), shape


def point_mass(model, q, u, p, m):
    return m * jnp.eye(2)


BEAD = Bead()
P = Params(k=2.0, ell=0.8)
OPTS = subject.solver_options(Options())


def closed_form(u, f, p=P):
    w = p.k * u + f
    r = jnp.linalg.norm(w, axis=-1, keepdims=True)
    return p.ell * w / r, 0.5 * (r[..., 0] / p.ell - p.k), r[..., 0]


def test_a_mechanism_of_ones_own_solves_as_its_closed_form_through_the_one_front_end():
    rng = np.random.default_rng(3)
    angle = rng.uniform(-np.pi, np.pi, 64)
    u = np.stack([np.cos(angle), np.sin(angle)], axis=-1) * rng.uniform(1.0, 2.0, (64, 1))
    f = rng.normal(scale=0.3, size=(64, 2))
    e = subject.solve(BEAD, u, P, f, OPTS)
    q, lam, r = closed_form(u, f)
    taut = np.asarray(r) > P.k * P.ell  # the cable stays taut all along the straight load path from f = 0
    taut &= np.all(np.linalg.norm(P.k * u[None] + np.linspace(0, 1, 101)[:, None, None] * f, axis=-1) > P.k * P.ell, 0)
    assert taut.sum() > 40
    np.testing.assert_array_equal(np.asarray(e.status)[taut], Status.CONVERGED)
    np.testing.assert_allclose(np.asarray(e.q)[taut], q[taut], atol=1e-10)
    np.testing.assert_allclose(np.asarray(e.lam)[taut, 0], lam[taut], atol=1e-10)
    # a point whose anchor lies inside the circle has no reference equilibrium, and disturbs no other point
    e2 = subject.solve(BEAD, np.concatenate([u[:3], [[0.1, 0.0]]]), P, np.zeros(2), OPTS)
    assert list(np.asarray(e2.status)) == [Status.CONVERGED] * 3 + [Status.OUTSIDE_WORKSPACE]


def test_its_compliance_modes_and_derivatives_are_the_closed_forms():
    u, f = np.array([[1.3, 0.4], [-0.9, 1.1]]), np.array([[0.1, -0.2], [0.0, 0.3]])
    q, lam, r = closed_form(u, f)
    tangent = np.stack([-q[:, 1], q[:, 0]], axis=-1) / P.ell
    c = subject.compliance(BEAD, [0], u, P, f, OPTS)
    expected = (P.ell / r)[:, None, None] * np.einsum("pi,pj->pij", tangent, tangent)
    np.testing.assert_allclose(np.asarray(c.full)[:, :2, :2], expected, atol=1e-10)
    np.testing.assert_allclose(np.asarray(c.full)[:, 2], 0.0, atol=1e-14)  # the bead stays in its plane
    e = subject.solve(BEAD, u, P, f, OPTS)
    m = np.array([0.5, 2.0])
    w2, shapes = vibrations.frequencies(BEAD, point_mass, e, *BEAD.arguments(u, P, f)[1:3], m, (2,))
    np.testing.assert_allclose(np.asarray(w2)[:, 0], np.asarray(r) / (P.ell * m), rtol=1e-10)
    # implicit derivatives through the whole continuation, in the load and in the spring's stiffness

    def solved(f, k):
        return subject.solve(BEAD, u[0], Params(k=k, ell=P.ell), f, OPTS).q

    def exact(f, k):
        return closed_form(u[0], f, Params(k=k, ell=P.ell))[0]

    truth = jax.jacfwd(exact, (0, 1))(f[0], P.k)
    for derivative in (jax.jacfwd, jax.jacrev):
        for got, want in zip(derivative(solved, (0, 1))(f[0], P.k), truth, strict=True):
            np.testing.assert_allclose(got, want, atol=1e-9)
