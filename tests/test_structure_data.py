"""A structure is data: its arrays are arguments of the compiled programs, padded to a size bucket.

Padding is exact (a structure solved in its own bucket and in a larger one gives the same results), sharing
is real (a second structure of a bucket compiles nothing), and a process that builds many structures keeps
its memory mappings flat. The structures are Kenner-type prisms with the bottom fixed, a bar driven by an
input, tension-only top springs, masses, gravity and node loads."""

import math

import numpy as np
import pytest

import tensejax as tj
from tensejax import analyses, tensegrity
from tensejax.models import arrays, nodal
from tensejax.structure import Builder

import helpers

CONVERGED = tj.Status.CONVERGED


def prism(n: int = 4, *, rest: float = 0.3, bar: float = 2.1656, radius: float = 1.0, mass: float = 0.01, name="prism"):
    """A Kenner-type n-prism: bottom fixed on a circle, top drawn at 120 degrees of twist (not an equilibrium),
    bar 0 of input length ``ell``, tension-only top springs of rest length ``rest``, verticals of rest 0."""
    b = Builder(name)
    for i in range(n):
        a = 2 * math.pi * i / n
        b.node(f"B{i}", [radius * math.cos(a), radius * math.sin(a), 0.0], support="fixed")
    for i in range(n):
        a = 2 * math.pi * i / n + math.radians(120.0)
        b.node(f"T{i}", [radius * math.cos(a), radius * math.sin(a), 1.8], mass=mass)
    for i in range(n):
        b.bar(f"B{i}", f"T{i}", length="ell" if i == 0 else bar, name=f"bar{i}")
        b.spring(f"T{i}", f"T{(i + 1) % n}", stiffness=1.0, rest_length=rest, tension_only=True, name=f"top{i}")
        b.spring(f"B{(i + 1) % n}", f"T{i}", stiffness=1.0, rest_length=0.0, name=f"vertical{i}")
    return b.input("ell", bar).gravity([0.0, 0.0, -9.81]).output(*(f"T{i}" for i in range(n))).build()


def larger(bucket: nodal.Bucket) -> nodal.Bucket:
    """The next size up of every padded size of ``bucket`` (the inputs stay)."""
    springs, constraints = arrays.cheap_step(bucket.springs + 1), arrays.size_step(bucket.constraints + 1)
    return nodal.Bucket(
        nodes=arrays.cheap_step(bucket.nodes + 1),
        coordinates=arrays.size_step(bucket.coordinates + 1),
        constraints=constraints,
        springs=springs,
        members=springs + constraints,
        inputs=bucket.inputs,
    )


@pytest.fixture(scope="module")
def both():
    """The prism prepared in its own bucket and in the next larger one."""
    s = prism()
    t = tensegrity.prepare(s)
    big = tensegrity.prepare(s, bucket=larger(t.bucket))
    assert t.status == big.status == CONVERGED and big.bucket != t.bucket
    return t, big


def loaded_inputs(t, n=16, seed=0):
    rng = np.random.default_rng(seed)
    ell = rng.uniform(2.0, 2.3, (n, 1))
    f = np.zeros((n,) + t.loads.shape)
    f[:, t.structure.node("T0")] = rng.normal(scale=0.05, size=(n, 3))
    f[-1, t.structure.node("T1"), 2] = -50.0  # far beyond what the prism sustains: a status, not a result
    return ell, f


def test_padding_is_exact(both):
    """Equilibria, member forces and lengths, multipliers, statuses, load factors, stability margins and
    compliance are the same in the structure's own bucket and in a larger one, to 1e-12, and so is the
    reference equilibrium relaxed from the drawing. (The modes, derivatives and relaxed drawings of padded
    structures are checked against independent models in test_structures.py.)"""
    t, big = both
    np.testing.assert_allclose(big.z_ref, t.z_ref, atol=1e-12)
    ell, f = loaded_inputs(t)
    a, b = tensegrity.solve(t, ell, loads=f), tensegrity.solve(big, ell, loads=f)
    np.testing.assert_array_equal(a.status, b.status)
    assert np.sum(np.asarray(a.status) == CONVERGED) >= len(ell) - 2 and np.asarray(a.status)[-1] != CONVERGED
    for field in ("nodes", "member_length", "member_force", "output", "min_reduced_hessian_eig", "load_factor"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-12, err_msg=field)
    np.testing.assert_allclose(a.lam, b.lam, atol=1e-12)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)

    ca, cb = (tensegrity.compliance(x, ["T0", "T2"], ell, loads=f) for x in (t, big))
    np.testing.assert_allclose(ca.full, cb.full, atol=1e-12)


def test_a_second_structure_of_a_bucket_compiles_nothing(both):
    """Another prism of the same bucket (other rest lengths, bar lengths, masses, drawing): its preparation,
    solves, compliance and modes trace and compile no program (JAX's monitoring events)."""
    t, _ = both
    ell, f = loaded_inputs(t, seed=3)
    ell, f = ell[:-1], f[:-1]  # all within what the prisms sustain
    tensegrity.solve(t, ell, loads=f), tensegrity.compliance(t, "T1", ell, loads=f), analyses.modes(t, ell, loads=f)

    def other():
        s = prism(rest=0.25, bar=2.2, radius=1.1, mass=0.02, name="another prism")
        u = tensegrity.prepare(s)
        e = tensegrity.solve(u, ell, loads=f)
        return u, e, tensegrity.compliance(u, "T1", ell, loads=f), analyses.modes(u, ell, loads=f)

    (u, e, c, m), events = helpers.compiled_by(other)
    assert u.bucket == t.bucket and events == []
    assert np.all(np.asarray(e.status) == CONVERGED) and np.all(np.isfinite(c.full)) and np.all(m.omega2 > 0)
    assert not np.allclose(e.nodes, tensegrity.solve(t, ell, loads=f).nodes)  # another structure indeed


def _mappings() -> int:
    with open("/proc/self/maps") as f:
        return sum(1 for _ in f)


def test_many_structures_keep_the_memory_mappings_flat(both):
    """200 structures of one bucket built in a loop and solved: the process's memory mappings stay within a
    fixed bound (each compiled program holds some 2,000 of them; vm.max_map_count is 65,530)."""
    rng = np.random.default_rng(4)
    counts = []
    for k in range(200):
        s = prism(rest=rng.uniform(0.1, 0.4), bar=rng.uniform(2.0, 2.3), radius=rng.uniform(0.9, 1.1), name=f"p{k}")
        e = tensegrity.solve(tensegrity.prepare(s), loads={"T0": list(rng.normal(scale=0.05, size=3))})
        assert int(e.status) == CONVERGED
        counts.append(_mappings())
    assert max(counts[20:]) - counts[20] < 100, (counts[20], max(counts[20:]))
