"""The 3-PUPS spatial tensegrity mechanism (Arsenault & Gosselin, Sec. 2 and 3).

Everything here is a pure function of pytrees. Generalised coordinates (Eq. 9)

    q = [xi1, xi2, xi3, alpha1, beta1, alpha2, beta2, alpha3, beta3],

inputs ``rho = [rho1, rho2, rho3]`` (Eq. 8), external loads as a :class:`Loads` pytree.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..engine.model import Description, Kind, Model, dataless
from ..engine.solution import Status
from . import pups3_closed as closed
from .pups3_closed import actuator_axes

SQRT3 = closed.SQRT3
GAMMA = 2.0 * jnp.pi / 3.0  # angle between the passive prismatic joints (Fig. 2b)


class Params(NamedTuple):
    """Design parameters; every leaf is differentiable.

    K: transversal spring stiffness; base springs have ``base_ratio * K`` (Sec. 2: sqrt(3)/3).
    L: cable length. m: mass of each actuator sleeve and core. g: gravity. Lp: sleeve/core length
    (Eq. 5; it cancels from the energy when sleeve and core weigh the same).
    """

    K: float = 1.0
    L: float = 0.5**0.5
    m: float = 0.0
    g: float = 9.81
    Lp: float = 1.0
    base_ratio: float = SQRT3 / 3.0


class Loads(NamedTuple):
    """External loads: ``forces[i]`` acts on node C_i (Eq. 13); ``tripod`` at the tripod apex (Sec. 3.3)."""

    forces: jax.Array
    tripod: jax.Array


def zero_loads() -> Loads:
    return Loads(forces=jnp.zeros((3, 3)), tripod=jnp.zeros(3))


def base_nodes(xi: jax.Array) -> jax.Array:
    """Positions a_i of the base nodes A_i on the passive prismatic joints (Eq. 2), shape (3, 3)."""
    s, c = jnp.sin(GAMMA / 2), jnp.cos(GAMMA / 2)
    zero = jnp.zeros_like(xi[0])
    return jnp.stack(
        [
            jnp.stack([-xi[0] * s, -xi[0] * c, zero]),
            jnp.stack([xi[1] * s, -xi[1] * c, zero]),
            jnp.stack([zero, xi[2], zero]),
        ]
    )


def nodes(q: jax.Array, rho: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Base nodes A (Eq. 2) and effector nodes C = A + rho e (Eq. 4), each (3, 3) with rows i."""
    a = base_nodes(q[:3])
    e = actuator_axes(q[3::2], q[4::2])
    return a, a + rho[:, None] * e


def spring_lengths(q: jax.Array, rho: jax.Array) -> jax.Array:
    """Lengths l_1..l_6 of the base springs A_iA_{i+1} and transversal springs A_{i+1}C_i (Eq. 12)."""
    a, c = nodes(q, rho)
    a_next = jnp.roll(a, -1, axis=0)
    return jnp.concatenate([jnp.linalg.norm(a_next - a, axis=1), jnp.linalg.norm(c - a_next, axis=1)])


@jax.custom_jvp
def tripod_apex(c: jax.Array, L: jax.Array) -> jax.Array:
    """Apex T of the tripod of three struts of length L on C1, C2, C3 (Sec. 3.3): the point at
    distance L from every C_i on the side of the unit normal n of C1C2C3 that points away from the
    base, ``T = p + sqrt(L^2 - R^2) n`` with p the circumcentre and R the circumradius of C1C2C3
    (``centroid + L sqrt(2/3) n`` on the equilateral triangle the cables keep).

    Written for any triangle, not only the equilateral one, so that its gradient, the forces f_T
    puts on C1..C3, is the paper's "unique set of equivalent forces": the struts' axial forces, as
    in a pin-jointed tripod. (The equilateral formula gives the same equilibria and stability but
    a different share of the load between the cables and the nodes: other cable tensions.)
    """
    a, b = c[0] - c[2], c[1] - c[2]
    axb = jnp.cross(a, b)
    n = axb / jnp.linalg.norm(axb)
    p = c[2] + jnp.cross(jnp.dot(a, a) * b - jnp.dot(b, b) * a, axb) / (2.0 * jnp.dot(axb, axb))
    return p + jnp.sqrt(L**2 - jnp.sum((p - c[2]) ** 2)) * n


@tripod_apex.defjvp
def _tripod_apex_jvp(primals, tangents):
    """dT from the struts' length conditions |T - C_i|^2 = L^2 differentiated: m_i . dT = m_i . dC_i + L dL
    with m_i = T - C_i, solved by the adjugate (rows m_{i+1} x m_{i+2}) over det [m_1; m_2; m_3]. The same
    derivative as the formula's own, in far fewer operations at every order (the solver's KKT matrix
    differentiates it twice)."""
    (c, L), (dc, dL) = primals, tangents
    T = tripod_apex(c, L)
    m = T - c
    adj = jnp.cross(jnp.roll(m, -1, axis=0), jnp.roll(m, -2, axis=0))
    r = jnp.sum(m * dc, axis=1) + L * dL
    return T, r @ adj / jnp.dot(m[0], adj[0])


def energy(q: jax.Array, rho: jax.Array, params: Params, loads: Loads) -> jax.Array:
    """Potential energy U (Eq. 11) minus the work of the external loads (Eq. 13, and the tripod force).

    Zero-free-length springs: base springs ``base_ratio * K`` and transversal springs K. Gravity acts
    on the sleeve and core of each actuator, whose centres sum to ``2 a_i + rho_i e_i`` (Eq. 5).
    """
    a, c = nodes(q, rho)
    a_next = jnp.roll(a, -1, axis=0)
    base = jnp.sum((a_next - a) ** 2)
    transversal = jnp.sum((c - a_next) ** 2)
    springs = 0.5 * params.K * (params.base_ratio * base + transversal)
    gravity = params.m * params.g * jnp.sum(2.0 * a[:, 2] + (c - a)[:, 2])
    work = jnp.sum(loads.forces * c) + jnp.dot(loads.tripod, tripod_apex(c, params.L))
    return springs + gravity - work


def constraints(q: jax.Array, rho: jax.Array, params: Params) -> jax.Array:
    """Cable-length constraints phi_i = |c_i - c_{i+1}|^2 - L^2 (Eq. 10)."""
    _, c = nodes(q, rho)
    return jnp.sum((c - jnp.roll(c, -1, axis=0)) ** 2, axis=1) - params.L**2


def output(q: jax.Array, rho: jax.Array) -> jax.Array:
    """Effector position x = centroid of C1, C2, C3 (Eq. 15)."""
    return jnp.mean(nodes(q, rho)[1], axis=0)


def model_output(q: jax.Array, rho: jax.Array, params: Params) -> jax.Array:
    """:func:`output` in the signature of :attr:`Model.output` (the parameters are not needed)."""
    return output(q, rho)


def closed_form_q(rho: jax.Array, L: jax.Array) -> jax.Array:
    """Unloaded equilibrium q from the closed form of Sec. 4.1 (Eqs. 19-25): xi_i = sqrt(3)L/3,
    a pure translation x of the effector with C_i = x + Q_e s'_i."""
    x = closed.direct(rho, L)
    a = closed.effector_points(L)  # a_i = s'_i (Sec. 4.1)
    c = x + closed.effector_points(L) @ closed.rotation().T
    e = (c - a) / rho[:, None]
    beta = -jnp.arcsin(jnp.clip(e[:, 0], -1.0, 1.0))
    alpha = jnp.arctan2(e[:, 2], e[:, 1])
    xi = jnp.full(3, SQRT3 * L / 3.0)
    return jnp.concatenate([xi, jnp.stack([alpha, beta], axis=1).reshape(-1)])


def warm_start(rho: jax.Array, params: Params) -> tuple[jax.Array, jax.Array]:
    """Closed-form unloaded q and whether it exists (rho_i > 0, S1 > 0: inside the workspace)."""
    ok = jnp.all(rho > 0) & (closed.S1(rho, params.L) > 0) & jnp.all(jnp.isfinite(rho))
    safe = jnp.where(ok, rho, closed.inverse(jnp.asarray(closed.HOME), params.L))
    return closed_form_q(safe, params.L), ok


def inverse_warm_start(x: jax.Array, params: Params) -> tuple[jax.Array, jax.Array]:
    """Closed-form actuator lengths for a target x (Eqs. 26-28) and whether x is usable (z > 0)."""
    ok = (x[2] > 0) & jnp.all(jnp.isfinite(x))
    return closed.inverse(jnp.where(ok, x, jnp.asarray(closed.HOME)), params.L), ok


def reference(params: Params, loads: Loads) -> tuple[Params, Loads]:
    """The problem whose equilibrium the closed form gives exactly: no gravity, no loads, and the
    paper's base-spring ratio. Load continuation starts here (Sec. 3.1)."""
    return params._replace(
        m=jnp.zeros_like(params.m), base_ratio=jnp.full_like(params.base_ratio, SQRT3 / 3.0)
    ), jax.tree.map(jnp.zeros_like, loads)


#: the 3-PUPS's members in the order of ``member_length`` and ``member_force``: the actuators A_iC_i, the
#: cables C_iC_{i+1}, the base springs A_iA_{i+1} and the transversal springs A_{i+1}C_i (Sec. 2)
MEMBERS = (
    *(f"actuator{i}" for i in (1, 2, 3)),
    *(f"cable{i}" for i in (1, 2, 3)),
    *(f"base{i}" for i in (1, 2, 3)),
    *(f"transversal{i}" for i in (1, 2, 3)),
)


#: the 3-PUPS's nodes in the order of :func:`node_positions`: the base nodes A_i, then the effector nodes C_i
NODES = ("A1", "A2", "A3", "C1", "C2", "C3")


def node_positions(q: jax.Array, rho: jax.Array) -> jax.Array:
    """The nodes (6, 3) in the order of :data:`NODES` (Eqs. 2, 4)."""
    return jnp.concatenate(nodes(q, rho))


def describe(q: jax.Array, lam: jax.Array, rho: jax.Array, params: Params, actuator_force: jax.Array) -> Description:
    """Quantities a user reads off an equilibrium: nodes, cable tensions 2 lambda_i L (Eq. 40 gives
    sqrt(3)KL/3 unloaded), spring lengths (Eq. 12), and every member's length and force in the order of
    :data:`MEMBERS`, tension positive: an actuator pushing with dEta/du_i carries -dEta/du_i (Eq. 39 gives
    -K rho_i unloaded), a zero-free-length spring its stiffness times its length."""
    a, c = nodes(q, rho)
    tension = 2.0 * lam * params.L
    springs = spring_lengths(q, rho)
    k = jnp.concatenate([jnp.full(3, params.base_ratio * params.K), jnp.full(3, params.K)])
    return Description(
        nodes={"A": a, "C": c},
        cable_tension=tension,
        spring_length=springs,
        member_length=jnp.concatenate([rho, jnp.full(3, params.L), springs]),
        member_force=jnp.concatenate([-actuator_force, tension, k * springs]),
    )


def admissible(lam: jax.Array, actuator_force: jax.Array) -> jax.Array:
    """Taut cables (lambda > 0, Sec. 3.3 condition 1) and compressed actuators (condition 2)."""
    status = jnp.where(jnp.all(actuator_force > 0), Status.CONVERGED, Status.ACTUATOR_IN_TENSION)
    return jnp.where(jnp.all(lam > 0), status, Status.CABLE_SLACK)


MODEL = Model(
    Kind(
        name="pups3",
        n_q=9,
        n_constraints=3,
        energy=dataless(energy),
        constraints=dataless(constraints),
        output=dataless(model_output),
        warm_start=dataless(warm_start),
        inverse_warm_start=dataless(inverse_warm_start),
        reference=dataless(reference),
        describe=dataless(describe),
        admissible=dataless(admissible),
        nodes=dataless(node_positions),
    )
)
