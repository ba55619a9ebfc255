"""Property tests (hypothesis): random inputs, parameters and loads over wide ranges, extremes included,
and random bad command lines and corrupted structure files.

CI runs a fixed, small number of cases (``max_examples`` below, derandomized so that a run is
reproducible; docs/reliability.md lists them); ``TENSEJAX_FUZZ_EXAMPLES=200`` tries more. A solver case
is a batch of 10 points under the default options, the shape tests/test_batch.py compiles: the fuzzing
adds no compilation of the solver, and one call checks ten random points.

What CONVERGED must mean is checked independently of the solver's flags: the KKT pieces are rebuilt from
the model's energy and constraints by jax.grad, jax.hessian and jax.jacfwd, then numpy takes the null
space of the constraint Jacobian (SVD), the reduced Hessian's eigenvalues (eigvalsh) and least-squares
multipliers (lstsq)."""

import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tensejax as tj
from tensejax.cli import run
from tensejax.cli.app import build_parser
from tensejax.models import pups3

N = 10
EXAMPLES = int(os.environ.get("TENSEJAX_FUZZ_EXAMPLES", "0"))
FUZZ = settings(
    deadline=None,
    derandomize=EXAMPLES == 0,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
)


def examples(n: int) -> settings:
    return settings(FUZZ, max_examples=EXAMPLES or n)


# --- the solver -----------------------------------------------------------------------------------

SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -1.0, 1e-300, 1e300, 1e8]


def real(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def point(draw):
    """One point: parameters over decades, an input that is a reachable pose (most), any triple of
    lengths, or an extreme value, and loads from none to far beyond any limit, sometimes non-finite."""
    K, L = 10.0 ** draw(real(-3, 3)), 10.0 ** draw(real(-1, 1))
    g = draw(st.sampled_from([9.81, -9.81, 1.0, 0.0]))
    m = draw(st.sampled_from([0.0, 0.0, 0.02, 0.3]) | real(0, 1)) * K / max(abs(g), 1.0)
    params = dict(K=K, L=L, m=m, g=g, Lp=10.0 ** draw(real(-1, 1)), base_ratio=10.0 ** draw(real(-1, 1)))
    kind = draw(st.sampled_from(["pose", "pose", "pose", "lengths", "extreme"]))
    if kind == "pose":  # the closed-form inverse (Eqs. 26-28) of a pose near the workspace, scaled by L
        x = [draw(real(-1, 1)) * L, draw(real(-1, 1)) * L, draw(real(0.2, 5)) * L]
        rho = np.asarray(tj.closed.inverse(jnp.asarray(x), L))
    elif kind == "lengths":
        rho = np.array([draw(real(0, 6)) * L for _ in range(3)])
    else:
        rho = np.array([draw(st.sampled_from(SPECIAL) | real(-10, 10)) for _ in range(3)])
    scale = K * L * 10.0 ** draw(real(-6, 1)) * draw(st.sampled_from([0.0, 1.0, 1.0]))
    forces = scale * np.array(draw(st.lists(real(-1, 1), min_size=9, max_size=9))).reshape(3, 3)
    tripod = scale * np.array(draw(st.lists(real(-1, 1), min_size=3, max_size=3)))
    if draw(st.integers(0, 9)) == 0:
        (forces if draw(st.booleans()) else tripod).flat[0] = draw(st.sampled_from(SPECIAL[:3]))
    return rho, params, forces, tripod


def batch(points):
    rho = np.stack([p[0] for p in points])
    params = tj.Params(**{k: np.array([p[1][k] for p in points]) for k in points[0][1]})
    return rho, params, np.stack([p[2] for p in points]), np.stack([p[3] for p in points])


@jax.jit
def kkt_pieces(q, lam, rho, params, forces, tripod):
    """From the model only (not the solver): d eta/dq, phi, the Hessian of eta in q, d phi/dq, dU/dq and
    d eta/drho at each point (Eqs. 13-14)."""

    def one(q, lam, rho, params, forces, tripod):
        loads = pups3.Loads(forces, tripod)
        eta = lambda q, rho: pups3.energy(q, rho, params, loads) + lam @ pups3.constraints(q, rho, params)  # noqa: E731
        return (
            jax.grad(eta)(q, rho),
            pups3.constraints(q, rho, params),
            jax.hessian(eta)(q, rho),
            jax.jacfwd(pups3.constraints)(q, rho, params),
            jax.grad(pups3.energy)(q, rho, params, loads),
            jax.grad(eta, argnums=1)(q, rho),
        )

    return jax.vmap(one)(q, lam, rho, params, forces, tripod)


def check_converged(e, rho, params, forces, tripod, tol: float):
    ok = np.asarray(e.status) == tj.Status.CONVERGED
    if not ok.any():
        return
    assert np.all(np.asarray(e.stable)[ok]) and np.all(np.asarray(e.load_factor)[ok] == 1.0)
    pieces = kkt_pieces(*(jnp.nan_to_num(jnp.asarray(a)) for a in (e.q, e.lam)), rho, params, forces, tripod)
    grad_q, phi, H, A, gU, force = (np.asarray(a) for a in pieces)
    for i in np.flatnonzero(ok):
        residual = max(np.abs(grad_q[i]).max(), np.abs(phi[i]).max())
        assert residual <= tol, f"point {i}: CONVERGED with KKT residual {residual:.3g} > tol"
        Z = np.linalg.svd(A[i])[2][3:].T  # orthonormal basis of null(d phi/dq)
        scale = max(1.0, np.abs(H[i]).max())
        eig = np.linalg.eigvalsh(Z.T @ H[i] @ Z)[0]
        assert eig > -1e-12 * scale, f"point {i}: CONVERGED with reduced-Hessian eigenvalue {eig:.3g}"
        lam = np.linalg.lstsq(A[i].T, -gU[i], rcond=None)[0]  # the multipliers from q alone
        assert np.all(lam > -1e-9 * max(1.0, np.abs(lam).max())), f"point {i}: slack cable, lambda = {lam}"
        assert np.all(force[i] > -1e-9 * max(1.0, np.abs(force[i]).max())), f"point {i}: actuator in tension"


FIELDS = ("x", "q", "lam", "rho", "cable_tension", "actuator_force", "residual", "min_reduced_hessian_eig")


@examples(8)
@given(st.lists(point(), min_size=N, max_size=N))
def test_solve_fuzz(points):
    rho, params, forces, tripod = batch(points)
    e = tj.solve(rho, params, forces=forces, tripod=tripod)  # never raises: one status per point
    status = np.asarray(e.status)
    assert set(status.tolist()) <= {int(s) for s in tj.Status}
    bad = ~(np.isfinite(rho).all(1) & np.isfinite(forces).all((1, 2)) & np.isfinite(tripod).all(1))
    assert np.all(status[bad] == tj.Status.INVALID_INPUT) and np.all(np.isnan(np.asarray(e.x)[bad]))
    np.testing.assert_array_equal(np.asarray(e.stable), status == tj.Status.CONVERGED)
    check_converged(e, rho, params, forces, tripod, tj.Options().tol)
    if bad.any() and not bad.all():  # the bad points replaced by a good one: nothing else changes
        j = np.flatnonzero(~bad)[0]
        fix = lambda a: np.where(bad.reshape((-1,) + (1,) * (a.ndim - 1)), a[j], a)  # noqa: E731
        clean = tj.solve(fix(rho), tj.Params(*map(fix, params)), forces=fix(forces), tripod=fix(tripod))
        for k in FIELDS:
            np.testing.assert_allclose(np.asarray(getattr(clean, k))[~bad], np.asarray(getattr(e, k))[~bad],
                                       rtol=1e-12, atol=1e-12, equal_nan=True, err_msg=k)  # fmt: skip


# --- the command line -----------------------------------------------------------------------------

BAD_NUMBER = ["nan", "inf", "-inf", "abc", "", "1e999", "1..2", "0x1g"]
BAD_INT = ["abc", "1.5", "", "nan", "1e3"]


def _options():
    """(subcommand, option, kind, nargs) for every numeric or choice option of every subcommand."""
    import argparse

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for name, parser in sub.choices.items():
        for a in parser._actions:
            kind = "choice" if a.choices else getattr(a.type, "__name__", None)
            if a.option_strings and kind in ("choice", "int", "finite_float", "positive_float"):
                found.append((name, a.option_strings[-1], kind, a.nargs if isinstance(a.nargs, int) else 1))
    return sub.choices, found


COMMANDS, OPTIONS = _options()


@st.composite
def bad_command_line(draw):
    how = draw(st.sampled_from(["value", "value", "unknown option", "stray word", "unknown command"]))
    if how == "unknown command":
        word = draw(st.text("abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12))
        return [word] if word not in COMMANDS else [word + "_"]
    name, option, kind, nargs = draw(st.sampled_from(OPTIONS))
    if how == "unknown option":
        return [name, "--no-such-option" + draw(st.text("xyz", max_size=3))]
    if how == "stray word":
        return [name, "stray"]
    bad = draw(st.sampled_from(BAD_INT if kind == "int" else ["zzz-not-a-choice"] if kind == "choice" else BAD_NUMBER))
    if kind == "positive_float":
        bad = draw(st.sampled_from(BAD_NUMBER + ["0", "-1", "-1e-300"]))
    return [name, option, *([bad] + ["1"] * (nargs - 1))]


@examples(60)
@given(bad_command_line())
def test_bad_command_lines_exit_2_with_one_line(capsys, argv):
    assert run(argv) == 2, argv
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err, (argv, err)


NUMBER = re.compile(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?")


@pytest.fixture(scope="module")
def description():
    from tensejax import structure

    return (structure.EXAMPLES / "pups3.json").read_text()


@st.composite
def damage(draw, text: str):
    how = draw(st.sampled_from(["truncate", "number", "bytes"]))
    if how == "truncate":
        return "truncate", text[: draw(st.integers(0, text.rindex("}") - 1))].encode()
    if how == "number":
        spans = [m.span() for m in NUMBER.finditer(text)]
        a, b = draw(st.sampled_from(spans))
        value = draw(st.sampled_from(["null", '"x"', "[]", "{}", "-1e999", "NaN", "-1", "0"]))
        return "number", (text[:a] + value + text[b:]).encode()
    k = draw(st.integers(0, len(text) - 1))
    return "bytes", text[:k].encode() + draw(st.binary(min_size=1, max_size=8)) + text[k + 1 :].encode()


@examples(25)
@given(data=st.data())
def test_corrupted_structure_files_exit_2_with_one_line(description, tmp_path_factory, capsys, data):
    how, content = data.draw(damage(description))
    path = tmp_path_factory.mktemp("corrupt") / "s.json"
    path.write_bytes(content)
    code = run(["selfstress", "--structure", str(path), "--json"])
    out = capsys.readouterr()
    assert "Traceback" not in out.err and code != 1, out.err
    if how == "truncate":
        assert code == 2
    if code == 2:
        assert len(out.err.strip().splitlines()) == 1 and out.err.startswith("error: "), out.err
    else:  # the damage left a valid description (a number for a number, bytes inside a name)
        assert code == 0 and json.loads(out.out)
