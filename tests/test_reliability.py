"""Reliability (issue 15): failed points never cost the others, statuses say what is true, every
documented transform runs batched and sharded without LAPACK, the CLI's exit codes mean what they say.

Few compiled shapes: one program (batched solve, its jacfwd and grad w.r.t. K, compliance, principal
stiffnesses) on batches of 4 points, run on several batches; one paper-criterion solve of 10 points; the
default-options solve of 10 points is the one tests/test_batch.py compiles."""

import json
import os
import subprocess
import sys
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tensejax as tj
from tensejax import design, stability, stiffness
from tensejax.analyses.statics import validate_params
from tensejax.cli import run
from tensejax.loads import direction

M = 0.002  # m g = 0.0196 K: gravity makes the equilibrium depend on K
GOOD = np.array([[2.0, 2.1, 1.9], [2.2, 2.0, 2.0], [1.8, 1.9, 2.0]])
OUTSIDE = [0.5, 0.5, 3.0]  # S1 < 0: no equilibrium (the point)
BATCHES = {  # 4 points each: one compiled program serves them all
    "outside": np.vstack([GOOD, [OUTSIDE]]),
    "nan": np.vstack([GOOD, [[np.nan, 2.0, 2.0]]]),
    "good_and_first": np.vstack([GOOD, GOOD[:1]]),
    "first_x4": np.repeat(GOOD[:1], 4, axis=0),
}
LAPACK = ("lapack", "getrf", "geqrf", "syevd", "potrf", "gesdd", "gesvd")


def program(K, rho):
    """The batched solve, jax.grad of the nansum of its effector heights and jax.jacfwd of its effector
    positions w.r.t. K, the compliance at its equilibria and their principal stiffnesses."""

    def total(K):
        e = tj.solve(rho, tj.Params(K=K, m=M))
        return jnp.nansum(e.x[..., 2]), e

    (value, e), grad = jax.value_and_grad(total, has_aux=True)(K)
    dx = jax.jacfwd(lambda K: tj.solve(rho, tj.Params(K=K, m=M)).x)(K)
    comp = stiffness.compliance_at(e, tj.Params(K=K, m=M))
    pr = stiffness.principal(comp, K)
    return {
        "x": e.x,
        "status": e.status,
        "value": value,
        "grad": grad,
        "dx": dx,
        "blocks": comp.blocks,
        "principal": pr.stiffness,
        "directions": pr.directions,
    }


@pytest.fixture(scope="module")
def lowered():
    return tj.jit(program).lower(1.0, BATCHES["outside"])


@pytest.fixture(scope="module")
def results(lowered):
    compiled = lowered.compile()
    out = {k: jax.tree.map(np.asarray, compiled(1.0, v)) for k, v in BATCHES.items()}
    h = 1e-5  # central differences of the value: truncation ~h^2, rounding ~1e-16 / h
    out["fd"] = [float(compiled(1.0 + s, BATCHES["good_and_first"])["value"]) for s in (h, -h)]
    out["fd_step"] = h
    return out


def test_no_lapack_custom_call_in_batched_programs(lowered):
    """Batched LAPACK custom calls hung two-device CPU runs: the solve, its jacfwd and grad, compliance
    and principal stiffnesses, and the inverse problem must lower without any."""
    inverse = jax.jit(lambda x: tj.inverse(x, tj.Params(m=M)).rho).lower(np.array([[0.1, 0.0, 2.0]] * 4))
    for text in (lowered.as_text(), inverse.as_text()):
        assert "while" in text  # the real program: the continuation loop is there
        found = [name for name in LAPACK if name in text.lower()]
        assert not found, f"LAPACK custom calls in a batched program: {found}"


def test_a_failed_point_contributes_zero_to_the_gradient(results):
    """The issue's acceptance: d/dK of nansum(x_z) over good points plus one outside the workspace (or one
    NaN input) is finite and equals the gradient over the good points alone."""
    good_only = results["good_and_first"]["grad"] - results["first_x4"]["grad"] / 4
    fd = (results["fd"][0] - results["fd"][1]) / (2 * results["fd_step"])  # over good_and_first
    np.testing.assert_allclose(results["good_and_first"]["grad"], fd, rtol=1e-7)
    assert abs(good_only) > 1e-4  # gravity: the heights do depend on K
    for name, status in (("outside", tj.Status.OUTSIDE_WORKSPACE), ("nan", tj.Status.INVALID_INPUT)):
        r = results[name]
        assert r["status"][3] == status and np.all(np.isnan(r["x"][3]))
        assert np.isfinite(r["grad"])
        np.testing.assert_allclose(r["grad"], good_only, rtol=1e-12)
        # forward mode: the failed point's tangent is exactly zero, the good ones are untouched
        assert np.all(r["dx"][3] == 0.0)
        np.testing.assert_allclose(r["dx"][:3], results["good_and_first"]["dx"][:3], rtol=1e-12)
        np.testing.assert_allclose(np.sum(r["dx"][:3, 2]), r["grad"], rtol=1e-10)  # forward = reverse


def test_compliance_and_principal_stiffness_next_to_a_failed_point(results):
    r, ref = results["outside"], results["good_and_first"]
    assert np.all(np.isnan(r["blocks"][3]))
    np.testing.assert_allclose(r["blocks"][:3], ref["blocks"][:3], rtol=1e-12, atol=1e-15)
    for C, k, d in zip(
        r["blocks"][:3].reshape(-1, 3, 3),
        r["principal"][:3].reshape(-1, 3),
        r["directions"][:3].reshape(-1, 3, 3),
        strict=True,
    ):
        np.testing.assert_allclose(C, C.T, atol=1e-12)
        w, v = np.linalg.eigh(C)  # independent truth for the Jacobi eigen-decomposition
        assert w[0] > 0
        np.testing.assert_allclose(k, 1.0 / w, rtol=1e-10)
        np.testing.assert_allclose(np.abs(d @ v), np.eye(3), atol=1e-8)  # the same eigenvectors, up to sign


def test_throw_is_refused_under_jit_instead_of_ignored():
    rho = np.array([[0.5, 0.5, 3.0]])
    with pytest.raises(ValueError, match="throw=True"):  # traced inputs: refused before tracing the solver
        jax.jit(lambda r: tj.solve(r, throw=True).x)(rho)
    with pytest.raises(ValueError, match="throw=True"):
        jax.grad(lambda L: tj.inverse(np.array([0.0, 0.0, 2.0]), tj.Params(L=L), throw=True).rho[0])(0.7)


def test_paper_saddle_and_running_out_of_trips_have_their_own_status():
    """Straight down at rho = (2, 2, 2) the symmetric branch goes on past the bifurcation near 0.45 K as a
    saddle: the paper's criterion accepts it, but its status must not say 'stable'. A load beyond any
    equilibrium, cut off after 6 trips, is MAX_TRIPS (continuation stopped by the cap), not MAX_STEPS."""
    f = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5, 0.0])
    tripod = np.stack([0 * f, 0 * f, -f], axis=1)
    tripod[-1] = [5.0, 0.0, 0.0]
    e = tj.solve(np.full((10, 3), 2.0), tripod=tripod, options=tj.Options(criterion="paper", max_trips=6))
    status, eig, stable = np.asarray(e.status), np.asarray(e.min_reduced_hessian_eig), np.asarray(e.stable)
    loaded = slice(0, 9)
    assert np.all(np.asarray(e.load_factor)[loaded] == 1.0)
    assert set(status[loaded][eig[loaded] > 0]) == {tj.Status.CONVERGED}
    assert set(status[loaded][eig[loaded] < 0]) == {tj.Status.SADDLE}
    assert 0 < np.sum(eig[loaded] < 0) < 9
    np.testing.assert_array_equal(stable, status == tj.Status.CONVERGED)  # one stability test
    assert status[-1] == tj.Status.MAX_TRIPS and e.load_factor[-1] < 1.0
    assert "max_trips" in tj.Status.MAX_TRIPS.message and "not a minimum" in tj.Status.SADDLE.message


def test_default_max_correction_does_not_jump_past_a_fold():
    """At rho = (2, 2, 2), tripod direction v1 = -50 deg, v2 = 15 deg, the branch folds at 0.157 K
    (tensejax.loads); with max_correction = 0.3 a whole-load increment of 0.2-0.3 K landed on another branch
    and was reported CONVERGED. Same batch shape and options as tests/test_batch.py (one compilation)."""
    f = np.linspace(0.05, 0.3, 10)
    d = direction(np.radians(-50.0), np.radians(15.0))
    e = tj.solve(np.full((10, 3), 2.0), tripod=f[:, None] * d)
    status = np.asarray(e.status)
    assert np.all(status[f < 0.15] == tj.Status.CONVERGED)
    assert not np.any(status[f > 0.16] == tj.Status.CONVERGED)


def test_boundary_path_refuses_a_ray_without_a_resolvable_crossing():
    L = 0.5**0.5
    with pytest.raises(ValueError, match="resolves S1"):  # along (1, 1, 1) S1 grows like rho^2
        stability.boundary_path(np.array([2.0, 2.0, 2.0]), np.ones(3) / 3**0.5, L)
    path = stability.boundary_path(np.array([2.0, 2.0, 2.0]), -np.ones(3) / 3**0.5, L, m=4)
    s1 = [float(tj.closed.S1(jnp.asarray(r), L)) for r in path]  # towards the real crossing: S1 -> 0+
    assert np.all(np.diff(s1) < 0) and 0 < s1[-1] < 1e-2 * s1[0]


def test_armijo_search_that_fails_everywhere_keeps_the_design(monkeypatch):
    """A gradient pointing uphill (here: of the wrong sign) makes every backtracking trial fail: the step
    is rejected and counted, not taken at the last trial length."""

    def uphill(problem, d):
        value = sum((float(getattr(d, k)) - 2.0) ** 2 for k in problem.free)
        return jnp.asarray(value), 0, design.Design(*(-2.0 * (float(v) - 2.0) for v in d))

    monkeypatch.setattr(design, "evaluate", uphill)
    out = design.optimise(design.problem("target"), 1)
    assert out["rejected_steps"] == 1
    assert out["history"][1]["design"] == out["history"][0]["design"]


# --- the command line -----------------------------------------------------------------------------


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_cli_internal_error_is_exit_1_and_a_bug_report(monkeypatch, capsys):
    monkeypatch.setattr(design, "run", lambda *a, **k: np.zeros(3).reshape(2, 2))  # numpy's ValueError: a bug
    assert run(["design", "--steps", "1"]) == 1
    assert "internal error, this is a bug" in _one_line(capsys.readouterr().err)
    for argv in (["--debug", "design", "--steps", "1"], ["design", "--steps", "1", "--debug"]):
        assert run(argv) == 1
        err = capsys.readouterr().err
        assert "Traceback" in err and "reshape" in err and "internal error" in err.strip().splitlines()[-1]
    monkeypatch.setattr(design, "run", lambda *a, **k: 1 / 0)
    assert run(["design", "--steps", "1"]) == 1
    assert "ZeroDivisionError" in _one_line(capsys.readouterr().err)


def test_cli_validation_error_is_exit_2(monkeypatch, capsys):
    monkeypatch.setattr(design, "run", lambda *a, **k: validate_params(tj.Params(K=-1.0)))  # tensejax's own check
    assert run(["design", "--steps", "1"]) == 2
    assert _one_line(capsys.readouterr().err) == "error: parameter K must be finite and > 0, got -1.0"


def test_cli_design_keeps_the_tensejax_cache(monkeypatch, capsys):
    """``tensejax design`` used to point jax at its own ~/.cache/tensejax/xla, past TENSEJAX_NO_CACHE and
    TENSEJAX_CACHE_DIR."""
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setattr(design, "run", lambda *a, **k: 1 / 0)
    try:
        run(["design", "--steps", "1"])
        assert jax.config.jax_compilation_cache_dir == before
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    capsys.readouterr()


CACHED = textwrap.dedent(
    """
    import jax, jax.numpy as jnp
    from tensejax.engine.cache import enable_persistent_cache
    assert enable_persistent_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    print(float(jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T)(jnp.ones((3, 3))).sum()))
    """
)


def test_a_corrupted_compilation_cache_falls_back_to_compiling(tmp_path):
    env = dict(os.environ, TENSEJAX_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("TENSEJAX_NO_CACHE", None)
    first = subprocess.run([sys.executable, "-c", CACHED], env=env, capture_output=True, text=True, timeout=300)
    entries = list((tmp_path / "cache").iterdir())
    assert first.returncode == 0 and entries
    for damage in (lambda data: data[: len(data) // 3], lambda data: os.urandom(len(data))):  # truncated, garbage
        for p in entries:
            p.write_bytes(damage(p.read_bytes()))
        again = subprocess.run([sys.executable, "-c", CACHED], env=env, capture_output=True, text=True, timeout=300)
        assert again.returncode == 0 and again.stdout == first.stdout
        assert again.stderr == ""  # no warning per entry on the command's stderr


def test_cache_off_and_elsewhere(monkeypatch, tmp_path):
    from tensejax.engine.cache import LOCKED_CACHE_BYTES, enable_persistent_cache

    before, limit = jax.config.jax_compilation_cache_dir, jax.config.jax_compilation_cache_max_size
    try:
        jax.config.update("jax_compilation_cache_max_size", -1)  # no limit set: filelock (a test dependency)
        assert enable_persistent_cache() and jax.config.jax_compilation_cache_max_size == LOCKED_CACHE_BYTES
        jax.config.update("jax_compilation_cache_max_size", 2**20)  # a limit of the user's own is kept
        assert enable_persistent_cache() and jax.config.jax_compilation_cache_max_size == 2**20
        monkeypatch.setenv("TENSEJAX_NO_CACHE", "1")
        assert enable_persistent_cache() is None and jax.config.jax_compilation_cache_dir == before
        monkeypatch.delenv("TENSEJAX_NO_CACHE")
        monkeypatch.setenv("TENSEJAX_CACHE_DIR", str(tmp_path / "c"))
        assert enable_persistent_cache() == str(tmp_path / "c")
        (tmp_path / "file").write_text("")
        monkeypatch.setenv("TENSEJAX_CACHE_DIR", str(tmp_path / "file"))  # not a folder: no cache, no error
        assert enable_persistent_cache() is None
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
        jax.config.update("jax_compilation_cache_max_size", limit)


def test_exported_programs_are_traced_once_and_loaded_again(monkeypatch, tmp_path):
    """cache.exported: the first call traces the function and writes its program to the cache folder; with
    the process's own table emptied (a new process), the program is loaded, not traced, and computes the
    same; a damaged file is a miss (traced and written again); other shapes and statics are other programs."""
    from tensejax.engine import cache

    traced = []

    def fun(a, b):
        traced.append(1)
        return {"sum": jnp.sin(a["x"]) + b, "n": jnp.sum(a["k"])}

    args = ({"x": np.linspace(0.0, 1.0, 5), "k": np.arange(3)}, np.ones(5))
    expected = jax.jit(fun)(*args)
    traced.clear()
    monkeypatch.setattr(cache, "_programs", {})
    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        same = lambda out: jax.tree.all(jax.tree.map(lambda a, b: np.array_equal(a, b), out, expected))  # noqa: E731
        assert same(cache.exported(fun, args, ("fun", 1))(*args)) and len(traced) == 1
        files = list((tmp_path / cache.PROGRAMS).glob("*.jaxexport"))
        assert len(files) == 1
        monkeypatch.setattr(cache, "_programs", {})
        assert same(cache.exported(fun, args, ("fun", 1))(*args)) and len(traced) == 1  # loaded
        files[0].write_bytes(os.urandom(100))
        monkeypatch.setattr(cache, "_programs", {})
        assert same(cache.exported(fun, args, ("fun", 1))(*args)) and len(traced) == 2  # damaged: traced again
        cache.exported(fun, args, ("fun", 2))
        cache.exported(fun, ({"x": np.zeros(4), "k": np.arange(3)}, np.ones(4)), ("fun", 1))
        assert len(list((tmp_path / cache.PROGRAMS).glob("*.jaxexport"))) == 3 and len(traced) == 4
        assert cache.exported(fun, args, ("fun", lambda: 0)) is None  # a lambda has no name in another process
        jax.config.update("jax_compilation_cache_dir", None)
        assert cache.exported(fun, args, ("fun", 1)) is None  # no cache folder (TENSEJAX_NO_CACHE=1)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_processes_trace_and_compile_one_program_one_at_a_time(tmp_path):
    """cache._locked: while this process holds a program's lock, another process that needs the same
    program waits (it would otherwise compile it as well), and goes on once the lock is released."""
    from tensejax.engine import cache

    path = tmp_path / cache.PROGRAMS / "program.jaxexport"
    code = (
        "import time; from pathlib import Path; from tensejax.engine import cache\n"
        f"print('ready', flush=True)\nwith cache._locked(Path({str(path)!r})): print(time.time())"
    )
    with cache._locked(path):
        other = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert other.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        assert other.poll() is None  # waiting on the lock
        released = time.time()
    assert float(other.communicate(timeout=60)[0]) >= released


def test_describe_names_only_what_another_process_finds_again():
    from tensejax.analyses.subject import direct_point
    from tensejax.engine import cache
    from tensejax.engine.batch import Point
    from tensejax.models.pups3 import MODEL

    assert (
        cache.describe((1, 2.5, "a", None, True))
        == "builtins.tuple(int:1, float:2.5, str:'a', NoneType:None, bool:True)"
    )
    point = "tensejax.engine.batch.Point(tensejax.analyses.subject.direct_point, builtins.tuple())"
    assert cache.describe(Point(direct_point)) == point
    kind = cache.describe(MODEL.kind)
    assert kind == cache.describe(MODEL.kind) and "tensejax.models.pups3.energy" in kind
    closure = (lambda k: lambda x: k * x)(2.0)
    assert cache.describe(closure) is None and cache.describe((1, lambda x: x)) is None
    assert cache.describe(np.ones(2)) is None and cache.describe(tj.Options()) is not None
    assert cache.describe(tj.Options(tol=1e-9)) != cache.describe(tj.Options())


def test_a_structure_finds_the_programs_of_another_of_its_bucket_in_another_process(tmp_path):
    """A structure is data: a fresh interpreter that prepares and solves a structure of a bucket another process
    has already solved in (here the Kenner 4-prism, then the same prism with other rest lengths and drawn
    elsewhere) finds every program in the persistent cache (every one written there, however short its
    compile: no cache miss) and traces no solver again (no new exported program)."""
    code = """
import json, sys, jax
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
from tensejax import structure, tensegrity
d = structure.load("kenner4").to_dict()
for m in d["members"]:
    if m["type"] == "spring":
        m["rest_length"] *= float(sys.argv[1])
d["nodes"] = {k: [1.1 * v for v in p] for k, p in d["nodes"].items()}
events = []
jax.monitoring.register_event_listener(lambda name, **_: events.append(name))
t = tensegrity.prepare(d)
e = tensegrity.solve(t, loads={"T1": [0.0, 0.0, -0.1]})
print(json.dumps({"bucket": list(t.bucket), "status": int(e.status),
                  "misses": events.count("/jax/compilation_cache/cache_misses"),
                  "hits": events.count("/jax/compilation_cache/cache_hits")}))
"""
    env = {**os.environ, "TENSEJAX_CACHE_DIR": str(tmp_path), "JAX_COMPILATION_CACHE_DIR": str(tmp_path)}
    run = lambda scale: json.loads(  # noqa: E731
        subprocess.run(
            [sys.executable, "-c", code, str(scale)], capture_output=True, text=True, timeout=600, check=True, env=env
        ).stdout
    )
    first = run(1.0)
    programs = sorted(p.name for p in (tmp_path / "programs").iterdir())
    second = run(0.8)
    assert first["bucket"] == second["bucket"] and first["status"] == second["status"] == tj.Status.CONVERGED
    assert first["misses"] > 0 and second["misses"] == 0 and second["hits"] >= first["misses"]
    assert sorted(p.name for p in (tmp_path / "programs").iterdir()) == programs
