"""Small vibrations about an equilibrium (beyond the paper: its conclusion notes that the prism's
instantaneous mobility "leads to vibrations about its equilibrium configurations").

With the actuator inputs u held, the motion stays on the constraint manifold phi(q) = 0 (Eq. 10). About an
equilibrium (q*, lambda*) of eta (Eq. 13), with q = q* + Z w and Z an orthonormal basis of the tangent
space null(d phi / dq), Lagrange's equations linearise to the generalised eigenproblem

    Z^T H Z v = omega^2 Z^T M Z v,        H = d2 eta / dq2 (lambda* included: the cables' curvature),

M(q*) the mass matrix in q. It is reduced to a standard symmetric problem by the Cholesky factor of
Z^T M Z and solved by Jacobi rotations: no LAPACK call, so every function here runs under ``vmap``. The
frequencies are differentiable (forward and reverse, through the equilibrium's implicit derivatives).

The engine part (:func:`natural_modes`) takes any :class:`~tensejax.engine.model.Model` and a mass-matrix
function ``mass(q, u, params)``; :func:`pups3_mass_matrix` is the 3-PUPS's (DESIGN.md, "Small
vibrations": each sleeve and core a uniform thin rod of mass m and length Lp, the sleeve from A_i along
e_i, the core ending at C_i; cables, springs and tripod massless; an optional payload at the tripod apex).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, Point, map_points
from ..engine.kkt import lagrangian
from ..engine.linalg import eigh, linear_solve, tangent_basis
from ..engine.model import Model
from ..engine.solution import Equilibrium, Status
from ..models import pups3
from ..models.pups3 import Params
from .slices import pose_slice
from .statics import PUPS3, solve

# --- linear algebra (vmap-safe: no LAPACK) ---------------------------------------------------------


def cholesky(S: jax.Array) -> jax.Array:
    """Lower-triangular L with L L^T = S for a symmetric positive definite S, column by column (one rolled
    loop step each; a NaN on the diagonal when S is not positive definite)."""
    n = S.shape[0]
    rows = jnp.arange(n)

    def column(j, L):
        Lj = jax.lax.dynamic_index_in_dim(L, j, axis=0, keepdims=False)  # row j: its columns < j are final
        r = jax.lax.dynamic_index_in_dim(S, j, axis=1, keepdims=False) - L @ Lj
        return jax.lax.dynamic_update_index_in_dim(L, jnp.where(rows >= j, r / jnp.sqrt(r[j]), 0.0), j, axis=1)

    return jax.lax.fori_loop(0, n, column, jnp.zeros_like(S))


def generalised_eigh(H: jax.Array, M: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Eigenvalues w (ascending) and M-orthonormal eigenvectors V (columns) of H V = M V diag(w), H
    symmetric, M symmetric positive definite: S = L^-1 H L^-T with M = L L^T, then Jacobi
    (:func:`~tensejax.engine.linalg.eigh`: values differentiated by perturbation theory, vectors without
    derivatives)."""
    L = cholesky(M)
    S = linear_solve(L, linear_solve(L, H).T)
    S = 0.5 * (S + S.T)
    w, W = eigh(S)
    return w, jax.lax.stop_gradient(linear_solve(L.T, W))


# --- the engine part: any model, any mass matrix --------------------------------------------------


def natural_modes(model: Model, mass, q, lam, u, params, loads) -> tuple[jax.Array, jax.Array]:
    """omega^2 (k,) ascending and the mode shapes (k, n_q) in q about the equilibrium (q, lam) at inputs
    u, k = n_q - n_constraints: Z^T H Z v = omega^2 Z^T M Z v with H = d2 eta/dq2 (Eq. 13), Z
    (:func:`tangent_basis`) of null(d phi/dq), M = ``mass(q, u, params)``. Each mode Z v is normalised
    to unit modal mass (v^T Z^T M Z v = 1), its largest component positive. One point; vmap it. A padded
    model's (:meth:`~tensejax.engine.model.Model.padded`) padding coordinates are modes of their own, each on one
    padding coordinate: they come last, with omega^2 = inf."""
    H = jax.hessian(lagrangian, argnums=1)(model, q, lam, u, params, loads)
    Z = tangent_basis(jax.jacfwd(model.constraints)(q, u, params))
    w2, V = generalised_eigh(Z.T @ H @ Z, Z.T @ mass(q, u, params) @ Z)
    shapes = (Z @ V).T
    sign = jnp.sign(jnp.take_along_axis(shapes, jnp.argmax(jnp.abs(shapes), axis=1)[:, None], axis=1))
    shapes = shapes * sign
    padded = model.padded()
    if padded is None:
        return w2, shapes
    w2 = jnp.where(jnp.abs(shapes) @ padded > 0.5, jnp.inf, w2)
    order = jnp.argsort(w2)
    return w2[order], shapes[order]


def _mode_point(mass, model, q, lam, u, params, loads, extra):
    """:func:`natural_modes` at one equilibrium with the mass matrix ``mass(model, q, u, params, extra)``."""
    return natural_modes(model, lambda q, u, p: mass(model, q, u, p, extra), q, lam, u, params, loads)


def frequencies(subject, mass, e: Equilibrium, params, loads, extra, shape, chunk: int = DEFAULT_CHUNK):
    """omega^2 (..., k) and mode shapes (..., k, n_q) about the equilibria ``e`` of a
    :class:`~tensejax.analyses.subject.Subject` in its model's form, under ``params`` and ``loads`` made the
    model's, with the mass matrix ``mass(model, q, u, params, extra)`` (a module-level function; ``extra`` (...)
    per point: a payload, rod masses): one program for any model."""
    args = (e.q, e.lam, e.rho, params, loads, extra)
    return map_points(Point(_mode_point, (mass,)), args, shape, subject.chunk(chunk), shared=(subject.model,))


def modes_result(e: Equilibrium, w2, shapes, massive, rigid) -> Modes:
    """:class:`Modes` from omega^2 and shapes about the equilibria ``e``: NaN where an equilibrium failed or M is not
    positive definite on the tangent space (``massive`` false: INVALID_INPUT), UNSTABLE where an omega^2 other than
    a ``rigid`` mode's is not positive."""
    ok = e.status == Status.CONVERGED
    stable = ok & massive & jnp.all((w2 > 0) | rigid, axis=-1)
    omega = jnp.where(stable[..., None], jnp.sqrt(jnp.where(stable[..., None], w2, 1.0)), jnp.nan)
    status = jnp.where(ok & ~massive, Status.INVALID_INPUT, jnp.where(ok & ~stable, Status.UNSTABLE, e.status))
    return Modes(
        jnp.where(ok[..., None], w2, jnp.nan),
        omega,
        omega / (2 * np.pi),
        jnp.where(stable[..., None, None], shapes, jnp.nan),
        status.astype(jnp.int32),
        e,
        jnp.broadcast_to(jnp.asarray(rigid), w2.shape),
    )


# --- the 3-PUPS mass model -------------------------------------------------------------------------


def rod_mass(centre, axis, q, m, length) -> jax.Array:
    """Mass matrix in q of a uniform thin rod of mass m and given length with centre ``centre(q)`` and
    unit axis ``axis(q)`` (DESIGN.md): m Jp^T Jp + (m length^2 / 12) Je^T Je, J by jax.jacfwd."""
    Jp, Je = jax.jacfwd(centre)(q), jax.jacfwd(axis)(q)
    return m * Jp.T @ Jp + (m * length**2 / 12.0) * Je.T @ Je


def pups3_mass_matrix(q: jax.Array, rho: jax.Array, params: Params, payload=0.0) -> jax.Array:
    """Mass matrix (9, 9) of the 3-PUPS in q (Eq. 9): for each actuator i a sleeve (centre a_i + Lp/2 e_i)
    and a core (centre c_i - Lp/2 e_i), uniform thin rods of mass ``params.m`` and length ``params.Lp``
    along e_i (Eqs. 2-5); plus a point ``payload`` mass at the tripod apex (Sec. 3.3)."""
    half = 0.5 * params.Lp

    def parts(q):
        a, c = pups3.nodes(q, rho)
        e = pups3.actuator_axes(q[3::2], q[4::2])
        return a + half * e, c - half * e, e, pups3.tripod_apex(c, params.L)

    M = jnp.zeros((9, 9))
    for i in range(3):
        axis = lambda q, i=i: parts(q)[2][i]  # noqa: E731
        M += rod_mass(lambda q, i=i: parts(q)[0][i], axis, q, params.m, params.Lp)
        M += rod_mass(lambda q, i=i: parts(q)[1][i], axis, q, params.m, params.Lp)
    Jt = jax.jacfwd(lambda q: parts(q)[3])(q)
    return M + payload * Jt.T @ Jt


# --- 3-PUPS drivers: batched, with statuses --------------------------------------------------------


class Modes(NamedTuple):
    """Small vibrations about each equilibrium (leading batch shape kept; k = 6 for the 3-PUPS).

    omega2 (..., k): omega^2, ascending; omega (..., k) in rad/s and frequencies_hz (..., k) =
    omega / 2 pi, NaN where omega^2 < 0 or the equilibrium failed; modes (..., k, 9): mode shapes in q,
    unit modal mass; status (...): the equilibrium's :class:`~tensejax.engine.solution.Status`, UNSTABLE
    where some omega^2 <= 0 (rigid-body modes aside); equilibrium: the
    :class:`~tensejax.engine.solution.Equilibrium`; rigid (..., k): the rigid-body modes (omega = 0) of a
    structure free to move rigidly, none for the 3-PUPS.
    """

    omega2: jax.Array
    omega: jax.Array
    frequencies_hz: jax.Array
    modes: jax.Array
    status: jax.Array
    equilibrium: Equilibrium
    rigid: jax.Array


def validate_mass(params: Params, payload) -> None:
    """The mass matrix must be positive definite on the tangent space: m > 0 and Lp > 0 (the payload
    alone moves only the apex, 3 of the 6 degrees of freedom), payload >= 0."""
    for name, value in (("m", params.m), ("Lp", params.Lp)):
        if not isinstance(value, jax.core.Tracer) and not np.all(np.asarray(value, dtype=float) > 0):
            raise ValueError(
                f"small vibrations need {name} > 0 (got {value}): with massless actuators the mass matrix is "
                "singular (a payload alone moves only the tripod apex); give the sleeve and core mass --m"
            )
    if not isinstance(payload, jax.core.Tracer):
        p = np.asarray(payload, dtype=float)
        if not np.all(np.isfinite(p) & (p >= 0)):
            raise ValueError(f"payload must be a finite mass >= 0, got {payload}")


def _pups3_mass(model, q, rho, params, payload):
    return pups3_mass_matrix(q, rho, params, payload)


def modes_at(e: Equilibrium, params: Params = Params(), *, forces=None, tripod=None, payload=0.0, chunk=DEFAULT_CHUNK):
    """:class:`Modes` of the 3-PUPS about equilibria ``e`` (any batch shape, from ``tensejax.solve`` or
    ``tensejax.inverse``) reached under ``forces``/``tripod`` (which the Hessian needs: the tripod load's
    potential is curved) with a ``payload`` mass at the apex; the payload's weight must be part of
    ``tripod`` (:func:`modes` adds it)."""
    validate_mass(params, payload)
    _, params, loads, shape = PUPS3.arguments(e.rho, params, (forces, tripod))
    payload = jnp.broadcast_to(jnp.asarray(payload, dtype=float), shape)
    w2, shapes = frequencies(PUPS3, _pups3_mass, e, params, loads, payload, shape, chunk)
    massive = jnp.all(jnp.isfinite(w2), axis=-1) | (e.status != Status.CONVERGED)
    return modes_result(e, w2, shapes, massive, jnp.zeros(w2.shape[-1], dtype=bool))


def payload_weight(params: Params, payload) -> jax.Array:
    """The payload's weight as a tripod force, (0, 0, -payload g), shape (..., 3)."""
    w = jnp.asarray(payload, dtype=float) * jnp.asarray(params.g, dtype=float)
    return jnp.stack([jnp.zeros_like(w), jnp.zeros_like(w), -w], axis=-1)


def modes(
    rho,
    params: Params,
    *,
    forces=None,
    tripod=None,
    payload=0.0,
    criterion: str | None = None,
    chunk: int = DEFAULT_CHUNK,
) -> Modes:
    """Natural frequencies and mode shapes of the 3-PUPS at actuator lengths ``rho`` (..., 3) about the
    equilibrium of ``tensejax.solve`` under gravity, ``forces``, ``tripod`` and the weight of a
    ``payload`` mass at the tripod apex. Needs ``params.m > 0``."""

    validate_mass(params, payload)
    tripod = (0.0 if tripod is None else jnp.asarray(tripod, dtype=float)) + payload_weight(params, payload)
    e = solve(rho, params, forces=forces, tripod=tripod, criterion=criterion, chunk=chunk)
    return modes_at(e, params, forces=forces, tripod=tripod, payload=payload, chunk=chunk)


class FrequencyMap(NamedTuple):
    """Natural frequencies over the slice z of the Cartesian workspace, index [iy, ix] (as
    :func:`tensejax.slices.pose_slice`): ``modes`` a :class:`Modes` of leading shape (n, n), NaN
    outside; ``inside`` the poses with a stable equilibrium and rho in range."""

    x: np.ndarray
    y: np.ndarray
    z: float
    inside: np.ndarray
    modes: Modes

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.asarray(self.modes.frequencies_hz)


def frequency_map(
    z: float,
    n: int,
    params: Params,
    *,
    payload: float = 0.0,
    rho_min: float = 1.5,
    rho_max: float = 3.0,
    extent: float | None = None,
) -> FrequencyMap:
    """Frequencies and mode shapes at every pose of an n x n grid of the slice z: inverse statics
    (Sec. 3.2) under gravity and the payload's weight (:func:`tensejax.slices.pose_slice`), then
    :func:`modes_at` in one batch."""

    validate_mass(params, payload)
    tripod = np.asarray(payload_weight(params, payload))
    poses = pose_slice(z, n, params, tripod=tripod, rho_min=rho_min, rho_max=rho_max, extent=extent)
    r = modes_at(poses.equilibrium, params, tripod=tripod, payload=payload)
    inside = poses.inside[..., None]
    r = r._replace(
        omega2=np.where(inside, r.omega2, np.nan),
        omega=np.where(inside, r.omega, np.nan),
        frequencies_hz=np.where(inside, r.frequencies_hz, np.nan),
        modes=np.where(inside[..., None], r.modes, np.nan),
    )
    return FrequencyMap(poses.x, poses.y, poses.z, poses.inside, r)


def mode_nodes(q, rho, mode, L=Params().L, amplitude: float = 0.1) -> dict:
    """For drawing: nodes A, C (3, 3) and tripod apex T (struts of length L) at the equilibrium q and at
    q +- amplitude * mode / max|mode| (keys ``"0"``, ``"+"``, ``"-"``)."""
    q, mode = jnp.asarray(q, dtype=float), jnp.asarray(mode, dtype=float)
    rho = jnp.asarray(rho, dtype=float)
    out = {}
    for key, s in (("0", 0.0), ("+", amplitude), ("-", -amplitude)):
        a, c = pups3.nodes(q + s * mode / jnp.max(jnp.abs(mode)), rho)
        out[key] = {"A": np.asarray(a), "C": np.asarray(c), "T": np.asarray(pups3.tripod_apex(c, L))}
    return out


__all__ = [
    "FrequencyMap",
    "Modes",
    "cholesky",
    "frequency_map",
    "generalised_eigh",
    "mode_nodes",
    "modes",
    "modes_at",
    "modes_result",
    "frequencies",
    "natural_modes",
    "payload_weight",
    "pups3_mass_matrix",
    "rod_mass",
    "tangent_basis",
    "validate_mass",
]
