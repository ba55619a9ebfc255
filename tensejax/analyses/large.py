"""Large structures: the statics of :mod:`tensejax.analyses.tensegrity` on sparse matrices.

:func:`tensejax.tensegrity.prepare` gives a :class:`Large` structure where the dense engine would hold too much
(``solver="sparse"``, or ``"auto"`` above :data:`SPARSE_ABOVE` KKT unknowns): the member-by-member nodal model
(:mod:`tensejax.models.members`), relaxed from the drawing and solved by load continuation on the sparse KKT
system (:mod:`tensejax.engine.sparse`). :func:`tensejax.tensegrity.solve` and :func:`tensejax.tensegrity.compliance`
take it as they take a dense one and return the same results; a batch runs point by point, each point from the
reference along the straight path of its inputs, parameters and loads (no anchors). Derivatives are exact
(implicit differentiation, one sparse solve per direction): :func:`derivative` gives the tangent of an
equilibrium along any change of its inputs, parameters and loads.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..engine import sparse
from ..engine.continuation import Options
from ..engine.kkt import lerp
from ..engine.solution import Equilibrium, Status
from ..models import members
from ..models.nodal import StructureParams
from ..structures import description
from .described import Described

#: ``solver="auto"`` takes the sparse path for structures whose KKT system (coordinates and constraints, padded
#: to the dense engine's bucket) has more unknowns than this (benchmarks/README.md, "Large structures")
SPARSE_ABOVE = 384


@dataclasses.dataclass(frozen=True, eq=False)
class Large(Described):
    """A large structure ready for analysis: its member-by-member form (``layout``: the
    :class:`~tensejax.models.members.Sparse`), its KKT sparsity, the described params, loads and inputs, and the
    reference equilibrium ``z_ref = (q, lambda)`` (lambda without the gauge's) with its status. As a
    :class:`~tensejax.analyses.subject.Subject` it takes the arguments of a dense structure and solves them with
    the sparse solver (:func:`solve`), on the host."""

    structure: description.Structure
    layout: members.Sparse
    pattern: members.Pattern
    params: StructureParams
    loads: jax.Array
    inputs: jax.Array
    z: np.ndarray  # the reference equilibrium, the gauge's multipliers included
    status: int
    residual: float
    options: Options
    origin: sparse.Start | None  # the reference as continuation's start (None where it was not found)
    ordering: str  # SuperLU's settings (:func:`tensejax.engine.sparse.ordering_of`)

    @property
    def z_ref(self) -> jax.Array:
        return jnp.asarray(self.z[: self.layout.n_q + len(self.layout.constraints)])

    @property
    def nodes_ref(self) -> np.ndarray:
        return np.asarray(members.positions(self.layout.data, self.z[: self.layout.n_q]))

    @property
    def x_ref(self) -> jax.Array:
        return members.output(self.layout.data, jnp.asarray(self.z[: self.layout.n_q]))

    def solved(self, u, p, f, shape, opts: Options, chunk: int, rule=..., start=None, devices=None) -> Equilibrium:
        if start is not None:
            raise unavailable(self, "solve(start=...)")
        return solve(self, u, p, f, opts)

    def responses(self, e: Equilibrium, nodes, p, f, shape, chunk: int = 0) -> jax.Array:
        return jnp.asarray(compliance(self, e, np.asarray(nodes), p, f))


def unavailable(t: Large, what: str) -> ValueError:
    """The one-line error for an analysis that the sparse path does not have."""
    return ValueError(
        f"{what} is not available on the sparse solver (structure {t.structure.name!r}); prepare it with "
        "solver='dense' if it fits in memory"
    )


# --- compiled programs: the structure's arrays are arguments, so every structure of the same sizes shares them


@jax.jit
def _residual(d, z, theta0, theta1, t):
    return members.residual(d, z, *lerp(theta0, theta1, t))


@jax.jit
def _blocks(d, z, theta0, theta1, t):
    u, p, _ = lerp(theta0, theta1, t)
    return members.blocks(d, z, u, p)


@jax.jit
def _dF_dt(d, z, theta0, theta1, t):
    return jax.jvp(lambda s: members.residual(d, z, *lerp(theta0, theta1, s)), (t,), (jnp.ones_like(t),))[1]


@jax.jit
def _dF_dtheta(d, z, theta, dtheta):
    return jax.jvp(lambda th: members.residual(d, z, *th), (theta,), (dtheta,))[1]


@jax.jit
def _energy(d, q, theta):
    return members.energy(d, q, *theta)


@jax.jit
def _constraints(d, q, theta):
    return members.constraints(d, q, *theta[:2])


@jax.jit
def _admissible(d, z):
    n = d.gauge.shape[1]
    return members.admissible(d, z[n : n + d.con_i.shape[0]])


@functools.partial(jax.jit, static_argnums=3)
def _describe(d, z, theta, n_members):
    u, p, f = theta
    n = d.gauge.shape[1]
    length, force, spring_length = members.member_forces(d, z, u, p, n_members)
    lam = z[n:]
    act = jax.grad(members.lagrangian, argnums=3)(d, z[:n], lam, u, p, f)
    x = members.positions(d, z[:n])
    ell = members.resolve(d, u, p).length
    return x, members.output(d, z[:n]), act, length, force, spring_length, 2.0 * lam[: d.con_i.shape[0]] * ell


class _Path:
    """The continuation problem (:class:`tensejax.engine.sparse.Problem`) from theta0 to theta1."""

    def __init__(self, t: Large, theta0, theta1):
        self.t, self.theta0, self.theta1 = t, theta0, theta1
        self.d, self.n_q, self.ordering = t.layout.data, t.layout.n_q, t.ordering
        self.constant = t.origin if t.origin and _same_hessian(t, theta0, theta1) else None

    def residual(self, z, s):
        return np.asarray(_residual(self.d, z, self.theta0, self.theta1, s))

    def kkt(self, z, s, **shifts):
        return members.kkt_matrix(self.t.pattern, *_blocks(self.d, z, self.theta0, self.theta1, s), **shifts)

    def scales(self, K):
        return _scales_of(self.t.pattern, K)

    def dF_dt(self, z, s):
        return np.asarray(_dF_dt(self.d, z, self.theta0, self.theta1, s))

    def admissible(self, z):
        return int(_admissible(self.d, z))

    def energy(self, q):
        return float(_energy(self.d, q, self.theta0))

    def constraints(self, q):
        return np.asarray(_constraints(self.d, q, self.theta0))


def _same_hessian(t: Large, theta0, theta1) -> bool:
    """Whether the KKT matrix is the same at every point of the path from theta0 to theta1: a structure of springs
    of rest length 0 (each one's Hessian block k I whatever its length) and no bars or cables, the stiffnesses
    equal at both ends (the loads, and the inputs that drive nothing else, may differ)."""
    if len(t.layout.constraints):
        return False
    p0, p1 = (_resolved(t, th[0], th[1]) for th in (theta0, theta1))
    return bool(np.all(p0.rest_length == 0) & np.all(p1.rest_length == 0) & np.all(p0.stiffness == p1.stiffness))


def _resolved(t: Large, u, p: StructureParams) -> StructureParams:
    """:func:`tensejax.models.nodal.resolve` on the host: the parameters with the input-driven entries from u."""
    u = np.atleast_1d(np.asarray(u, dtype=float))
    src = jax.tree.map(np.asarray, t.layout.data.src)
    take = lambda i, v: np.where(i >= 0, u[np.maximum(i, 0)] if u.size else 0.0, v)  # noqa: E731
    return StructureParams(*(take(i, np.asarray(v, dtype=float)) for i, v in zip(src, p, strict=True)))


def _scales_of(pat: members.Pattern, K) -> tuple[float, float]:
    """The largest entries of the H and A blocks of K."""
    tiny = np.finfo(float).tiny
    return max(np.max(np.abs(K.data[pat.in_h]), initial=0.0), tiny), max(
        np.max(np.abs(K.data[pat.in_a]), initial=0.0), tiny
    )


def _theta(u, p, f):
    """(inputs, params, loads) as host arrays: the compiled programs' arguments."""
    return (np.asarray(u, dtype=float), StructureParams(*(np.asarray(a, dtype=float) for a in p)),
            np.asarray(f, dtype=float))  # fmt: skip


def prepare(s: description.Structure, opts: Options) -> Large:
    """The :class:`Large` form of ``s`` with its reference equilibrium relaxed from the drawing (as
    :func:`tensejax.tensegrity.prepare`; the last eight are kept)."""
    return _prepared(json.dumps(s.to_dict()), opts)


@functools.lru_cache(maxsize=8)
def _prepared(text: str, opts: Options) -> Large:
    from .tensegrity import _scales, refuse_unbalanced

    s = description.from_dict(json.loads(text))
    m = members.build(s)
    u, p, f = members.reference(s)
    refuse_unbalanced(m, f, p)
    t = Large(s, m, members.pattern(m), p, f, u, np.zeros(m.n_z), Status.MAX_STEPS, np.inf, opts, None, "colamd")
    theta = _theta(u, p, f)
    ell, k = _scales(s)
    z0, _ = sparse.relax(_Path(t, theta, theta), np.zeros(m.n_q), ell=ell, k=k, opts=opts._replace(criterion="exact"))
    t = dataclasses.replace(t, ordering=sparse.ordering_of(_Path(t, theta, theta).kkt(z0, 0.0)))
    path = _Path(t, theta, theta)
    r = sparse.start(path, z0, opts._replace(criterion="exact"))  # Newton at t = 0, then every equilibrium's checks
    if isinstance(r, sparse.Start):
        return dataclasses.replace(t, z=r.z, status=int(Status.CONVERGED), residual=r.residual, origin=r)
    return dataclasses.replace(t, z=r.z, status=int(r.status), residual=r.residual)


def _point(t: Large, u, p, f, opts: Options):
    """One point's equilibrium from the reference: the :class:`Equilibrium` fields (numpy) and the factorisation."""
    theta0, theta1 = _theta(t.inputs, t.params, t.loads), _theta(u, p, f)
    if not all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree.leaves(theta1)):
        return _fields(t, t.z, theta1, Status.INVALID_INPUT, 0, np.inf, 0.0, None, None)
    r = sparse.continuation(_Path(t, theta0, theta1), t.origin, opts)
    theta = lerp(theta0, theta1, r.t)
    return _fields(t, r.z, theta, r.status, r.iterations, r.residual, r.t, r.lu, r.stability)


def _fields(t: Large, z, theta, status, iterations, residual, load_factor, lu, stab):
    m = t.layout
    x, out, act, length, force, spring_length, tension = (
        np.asarray(a) for a in _describe(m.data, z, theta, len(t.structure.members))
    )
    stab = (False, -np.inf) if lu is None else stab or sparse.stability(_Path(t, theta, theta), z, 0.0, lu)
    n_c = len(m.constraints)
    gauge = np.max(np.abs(z[m.n_q + n_c :]), initial=0.0)
    if status == Status.CONVERGED and len(m.gauge):
        from .tensegrity import GAUGE_TOLERANCE

        if gauge > GAUGE_TOLERANCE * np.max(np.abs(force), initial=0.0):
            status = Status.UNBALANCED
    return dict(
        x=out, q=z[: m.n_q], lam=z[m.n_q : m.n_q + n_c], rho=np.asarray(theta[0]), nodes=x, cable_tension=tension,
        actuator_force=act, spring_length=spring_length, member_length=length, member_force=force,
        residual=np.float64(residual), iterations=np.int32(iterations), min_reduced_hessian_eig=np.float64(stab[1]),
        stable=np.bool_(stab[0]), status=np.int32(status), load_factor=np.float64(load_factor),
    )  # fmt: skip


def solve(t: Large, u, params: StructureParams, loads, opts: Options, progress=None) -> Equilibrium:
    """The equilibria at inputs u (..., n_inputs) under params and loads broadcast to the same batch shape
    (:meth:`~tensejax.analyses.described.Described.arguments`), point by point."""
    if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves((u, params, loads))):
        raise ValueError(
            "the sparse solver runs on the host: jax.jit, grad and vmap do not go through it; differentiate with "
            "tensejax.analyses.large.derivative, or prepare the structure with solver='dense'"
        )
    shape = u.shape[:-1]
    n = math.prod(shape)
    flat = lambda a, k: np.asarray(a).reshape((n,) + np.shape(a)[len(shape) :])  # noqa: E731
    U, F = flat(u, 1), flat(loads, 2)
    P = StructureParams(*(flat(a, 1) for a in params))
    points = []
    for i in range(n):
        points.append(_point(t, U[i], StructureParams(*(a[i] for a in P)), F[i], opts))
        if progress:
            progress(1)
    if not n:
        points = [_point(t, t.inputs, t.params, t.loads, opts)]
    out = {k: np.stack([p[k] for p in points]).reshape(shape + np.shape(points[0][k])) if n else
           np.zeros(shape + np.shape(points[0][k]), np.asarray(points[0][k]).dtype) for k in points[0]}  # fmt: skip
    return Equilibrium(**out)  # host arrays: the sparse solver runs on the host


def compliance(t: Large, e: Equilibrium, index: np.ndarray, params: StructureParams, loads) -> np.ndarray:
    """dx/df (..., 3n, 3n) of the nodes ``index`` at the equilibria e (:func:`solve`): G K^-1 [G^T; 0], G = dx/dq
    of those nodes, one sparse factorisation per point for every node and direction; NaN unless CONVERGED."""
    m = t.layout
    cols = (3 * index[:, None] + np.arange(3)).ravel()
    G = m.T[cols]  # (3n, n_q)
    rhs = np.zeros((m.n_z, len(cols)))
    rhs[: m.n_q] = G.T.toarray()
    out = np.full((math.prod(e.status.shape), len(cols), len(cols)), np.nan)
    for i, _, _, lu in _at_equilibria(t, e, params, loads):
        out[i] = G @ lu.solve(rhs)[: m.n_q]
    return out.reshape(e.status.shape + out.shape[1:])


def _at_equilibria(t: Large, e: Equilibrium, params: StructureParams, loads):
    """For each CONVERGED point i of the equilibria ``e`` (their batch flattened) under params and loads broadcast to
    it: (i, theta, z with the gauge's multipliers, the factorisation of the KKT matrix there)."""
    shape = e.status.shape
    n = math.prod(shape)
    flat = lambda a: np.asarray(a).reshape((n,) + np.shape(a)[len(shape) :])  # noqa: E731
    q, lam, rho, f = flat(e.q), flat(e.lam), flat(e.rho), flat(np.broadcast_to(loads, shape + t.loads.shape))
    P = StructureParams(*(flat(np.broadcast_to(a, shape + np.shape(b))) for a, b in zip(params, t.params, strict=True)))
    for i in np.flatnonzero(np.asarray(e.status).reshape(n) == Status.CONVERGED):
        theta = _theta(rho[i], StructureParams(*(a[i] for a in P)), f[i])
        yield i, theta, *_factored(t, q[i], lam[i], theta)


def _factored(t: Large, q, lam, theta):
    """z = (q, lam, the gauge's multipliers) and the factorisation of the KKT matrix there."""
    z = np.concatenate([q, lam, _gauge_multipliers(t, q, lam, theta)])
    return z, sparse.factor(_Path(t, theta, theta).kkt(z, 0.0), t.ordering)


def _gauge_multipliers(t: Large, q, lam, theta) -> np.ndarray:
    """The gauge's multipliers at (q, lam): least squares, zero for a supported structure."""
    r = len(t.layout.gauge)
    if not r:
        return np.zeros(0)
    g = np.asarray(_residual(t.layout.data, np.concatenate([q, lam, np.zeros(r)]), theta, theta, 0.0))[: t.layout.n_q]
    return -np.linalg.lstsq(t.layout.gauge.T, g, rcond=None)[0]


def derivative(t: Large, e: Equilibrium, params: StructureParams, loads, dinputs=None, dparams=None, dloads=None):
    """The tangent of one equilibrium ``e`` of ``t`` (:func:`solve` under ``params`` and ``loads``, CONVERGED, one
    point) along a change (dinputs, dparams, dloads) of its inputs, params and loads (each None: no change):
    implicit differentiation of the KKT system, K dz = -dF/dtheta, one sparse solve. Returns (dq, dlambda,
    dnodes (N, 3))."""
    if int(np.asarray(e.status)) != Status.CONVERGED:
        raise ValueError("derivative needs a CONVERGED equilibrium")
    m = t.layout
    theta = _theta(e.rho, params, loads)
    zero = jax.tree.map(jnp.zeros_like, theta)
    dtheta = (zero[0] if dinputs is None else jnp.asarray(dinputs, dtype=float),
              zero[1] if dparams is None else StructureParams(*(jnp.asarray(a, dtype=float) for a in dparams)),
              zero[2] if dloads is None else jnp.asarray(dloads, dtype=float))  # fmt: skip
    z, lu = _factored(t, np.asarray(e.q), np.asarray(e.lam), theta)
    dz = lu.solve(-np.asarray(_dF_dtheta(m.data, z, theta, dtheta)))
    dx = np.asarray(m.T @ dz[: m.n_q]).reshape(-1, 3)
    return dz[: m.n_q], dz[m.n_q : m.n_q + len(m.constraints)], dx


def mass_matrix(t: Large, mass, rods) -> sp.csr_matrix:
    """The mass matrix in q (n_q, n_q), sparse: node masses ``mass`` (N,) and members as uniform thin rods of
    masses ``rods`` (M,) (the blocks m/3 I, m/6 I of :func:`tensejax.models.nodal.mass_matrix`): T^T M_x T."""
    s = t.structure
    i = np.array([m.i for m in s.members], dtype=int)
    j = np.array([m.j for m in s.members], dtype=int)
    n = len(s.node_names)
    W = sp.coo_matrix((np.concatenate([rods / 3, rods / 3, rods / 6, rods / 6]),
                       (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))), shape=(n, n))  # fmt: skip
    W = W + sp.diags(np.asarray(mass, dtype=float))
    return (t.layout.T.T @ sp.kron(W, sp.eye(3)) @ t.layout.T).tocsc()


def modes(t: Large, e: Equilibrium, params: StructureParams, loads, rods: np.ndarray, count: int):
    """The ``count`` lowest natural modes about each equilibrium of ``e`` (:func:`solve`): Z^T H Z y = omega^2
    Z^T M Z y on the tangent space of the bars and cables, by Lanczos on the pencil (M S M, M) with S =
    Z (Z^T H Z)^-1 Z^T applied by the KKT factorisation (:func:`tensejax.engine.sparse.stability`): its largest
    eigenvalues are 1 / omega^2, the lowest frequencies. Returns omega^2 (..., count) ascending, the mode shapes
    (..., count, n_q) of unit modal mass and whether M is positive definite on q (...)."""
    m = t.layout
    n = math.prod(e.status.shape)
    count = min(count, m.n_q - len(m.constraints) - len(m.gauge))
    w2, shapes = np.full((n, count), np.nan), np.full((n, count, m.n_q), np.nan)
    massive = np.ones(n, dtype=bool)
    for i, theta, _, lu in _at_equilibria(t, e, params, loads):
        M = mass_matrix(t, _resolved(t, theta[0], theta[1]).mass, rods)
        if np.any(M.diagonal() <= 0):
            massive[i] = False
            continue
        theta_k, V = _lowest(lu, M, m.n_q, count)
        order = np.argsort(-theta_k)
        w2[i], shapes[i] = 1.0 / theta_k[order], V[:, order].T
    shape = e.status.shape
    return w2.reshape(shape + (count,)), shapes.reshape(shape + shapes.shape[1:]), massive.reshape(shape)


def _lowest(lu, M, n_q: int, count: int):
    """The ``count`` largest eigenvalues 1 / omega^2 of the pencil (M S M, M), S v = (K^-1 [v; 0])_q, and their
    M-orthonormal vectors (Lanczos, ARPACK)."""
    pad = np.zeros(lu.shape[0] - n_q)
    op = spla.LinearOperator((n_q, n_q), matvec=lambda v: M @ lu.solve(np.concatenate([M @ v, pad]))[:n_q], dtype=float)
    return spla.eigsh(op, k=count, M=M, which="LA", tol=1e-12, v0=np.ones(n_q))
