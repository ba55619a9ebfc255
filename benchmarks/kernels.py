"""The solver's per-point kernels written other ways, on the states the solver meets (loaded equilibria of
``equilibrium.py``'s conditions, 256 points: one chunk): compile time, µs per point and agreement.

- The linearisation (F, the KKT matrix J and dF/dt, Eq. 14) vmapped as tensejax runs it, against the same
  per-point jaxpr scalarised: every array entry its own batch vector (256,), evaluated entry by entry, so
  that every arithmetic operation is elementwise on batch vectors (the form that made the Jacobi
  eigenvalues 7x faster); structural operations without arithmetic (pad, scatter, select) fall back to
  arrays of shape (..., 256).
- The LU solve of J X = B (12 x 12, 2 and 13 right-hand sides; and 24 x 24 matrices with a KKT matrix's
  zero block, 2 and 25, the size of the nodal 3-PUPS): tensejax's rolled elimination (``linalg.lu_solve``:
  one loop step per column over the whole matrix, the rows left in place), the same with the pivot row
  swapped into place by masks at every step (tensejax's form before 2026-12-22), an elimination unrolled
  on the shrinking trailing submatrix (static slices), and, for 12 x 12, fully scalarised
  (``--scalar-rhs``: its right-hand side counts; 13 takes over a minute to compile).
- Broyden's rank-one update of an n x n inverse Jacobian (``continuation.first_increment``), n = 12 with
  5 steps (the hand model) and n = 24 with 7 (the nodal 3-PUPS), with a stand-in residual.

    python benchmarks/kernels.py [--repeat 20] [--scalar-rhs 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from equilibrium import MG, inputs  # benchmarks/equilibrium.py, beside this script
from jax.extend import core as jax_core
from report import emit, machine

import tensejax as tj
from tensejax.engine import kkt, linalg
from tensejax.engine.batch import CPU_COMPILER_OPTIONS
from tensejax.models.pups3 import MODEL, Params, zero_loads

B = 256  # one chunk
ARITHMETIC = {"mul": np.multiply, "add": np.add, "add_any": np.add, "sub": np.subtract, "div": np.divide}
UNARY = {"neg": jnp.negative, "sin": jnp.sin, "cos": jnp.cos, "sqrt": jnp.sqrt, "abs": jnp.abs}


def entries(shape, f) -> np.ndarray:
    """An object array of ``shape`` whose entry at idx is f(idx)."""
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(shape):
        out[idx] = f(idx)
    return out


def each(f, a: np.ndarray) -> np.ndarray:
    """f applied to every entry of the object array a."""
    return entries(a.shape, lambda idx: f(a[idx]))


def scalarised(x) -> np.ndarray:
    """An array (..., B) as an object array (...) of batch vectors (B,)."""
    return entries(x.shape[:-1], lambda idx: x[idx])


def stacked(a: np.ndarray) -> jax.Array:
    """The inverse of :func:`scalarised` (entries that are constants broadcast to (B,))."""
    flat = [jnp.broadcast_to(v, (B,)) for v in a.reshape(-1)]
    return jnp.stack(flat).reshape(a.shape + (B,)) if flat else jnp.zeros(a.shape + (B,))


def evaluate(jaxpr, consts, args):
    """Evaluate ``jaxpr`` (per point) on object arrays of batch vectors, entry by entry."""
    env = {}

    def read(v):
        return (
            entries(np.shape(v.val), lambda idx: np.asarray(v.val)[idx]) if isinstance(v, jax_core.Literal) else env[v]
        )

    for v, c in zip(jaxpr.constvars, consts, strict=True):
        env[v] = entries(np.shape(c), lambda idx, c=c: np.asarray(c)[idx])
    env.update(zip(jaxpr.invars, args, strict=True))
    for e in jaxpr.eqns:
        x, p, name = [read(v) for v in e.invars], e.params, e.primitive.name
        if name in ARITHMETIC:
            out = [ARITHMETIC[name](*x)]
        elif name in UNARY:
            out = [each(UNARY[name], x[0])]
        elif name == "integer_pow":
            out = [each(lambda v, y=p["y"]: jax.lax.integer_pow(v, y), x[0])]
        elif name == "convert_element_type":
            out = [each(lambda v, dtype=p["new_dtype"]: jnp.asarray(v).astype(dtype), x[0])]
        elif name == "dot_general":
            (lc, rc), batch = p["dimension_numbers"]
            assert not any(batch), "batched dot_general"
            out = [np.tensordot(x[0], x[1], axes=(list(lc), list(rc)))]
        elif name == "reduce_sum":
            out = [np.sum(x[0], axis=tuple(p["axes"]))]
        elif name == "broadcast_in_dim":
            shape = [1] * len(p["shape"])
            for i, d in enumerate(p["broadcast_dimensions"]):
                shape[d] = x[0].shape[i]
            out = [np.broadcast_to(x[0].reshape(shape), p["shape"]).copy()]
        elif name == "reshape":
            out = [x[0].reshape(p["new_sizes"])]
        elif name == "squeeze":
            out = [np.squeeze(x[0], axis=tuple(p["dimensions"]))]
        elif name == "transpose":
            out = [np.transpose(x[0], p["permutation"])]
        elif name == "slice":
            strides = p["strides"] or [1] * len(p["start_indices"])
            out = [x[0][tuple(map(slice, p["start_indices"], p["limit_indices"], strides))]]
        elif name == "concatenate":
            out = [np.concatenate(x, axis=p["dimension"])]
        elif name in ("jit", "custom_jvp_call"):
            inner = p["jaxpr"] if name == "jit" else p["call_jaxpr"]
            out = evaluate(inner.jaxpr, inner.consts, x)
        elif not x:  # a constant (iota)
            with jax.ensure_compile_time_eval():
                res = e.primitive.bind(**p)
            out = [
                entries(np.shape(r), lambda idx, r=r: np.asarray(r)[idx])
                for r in (res if e.primitive.multiple_results else [res])
            ]
        else:  # structure only (pad, scatter, select): as an array (..., B), batched along its last axis
            res = jax.vmap(lambda *a, e=e: e.primitive.bind(*a, **e.params), in_axes=-1, out_axes=-1)(*map(stacked, x))
            out = [scalarised(r) for r in (res if e.primitive.multiple_results else [res])]
        for v, o in zip(e.outvars, out, strict=True):
            env[v] = o if isinstance(o, np.ndarray) else entries((), lambda _, o=o: o)
    return [read(v) for v in jaxpr.outvars]


def scalarise(f, *example):
    """f (per point) as a function of batch-last arrays (..., B), scalarised (:func:`evaluate`)."""
    closed = jax.make_jaxpr(f)(*example)
    return lambda *args: [stacked(o) for o in evaluate(closed.jaxpr, closed.consts, [scalarised(a) for a in args])]


def lu_row_swaps(M, R):
    """linalg.lu_solve before 2026-12-22: the pivot row swapped into row k by masks at every step (a sum
    over the rows for the pivot row, two selects over the whole matrix), back substitution in row order."""
    n, rows, at = M.shape[0], jnp.arange(M.shape[0]), jax.lax.dynamic_index_in_dim

    def eliminate(k, W):
        col = at(W, k, axis=1, keepdims=False)
        is_p = rows == jnp.argmax(jnp.where(rows >= k, jnp.abs(col), -1.0))
        is_k = rows == k
        row_p = jnp.sum(jnp.where(is_p[:, None], W, 0.0), axis=0)
        W = jnp.where(is_k[:, None], row_p, jnp.where(is_p[:, None], at(W, k, axis=0, keepdims=False), W))
        col = jnp.where(is_k, jnp.sum(jnp.where(is_p, col, 0.0)), jnp.where(is_p, at(col, k, 0, keepdims=False), col))
        return W - jnp.where(rows > k, col / row_p[k], 0.0)[:, None] * row_p[None, :]

    W = jax.lax.fori_loop(0, n - 1, eliminate, jnp.concatenate([M, R], axis=1))

    def substitute(j, X):
        i = n - 1 - j
        return X.at[i].set((W[i, n:] - W[i, :n] @ X) / W[i, i])

    return jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(R))


def lu_unrolled(M, R):
    """Gaussian elimination with partial pivoting unrolled: step k works on the trailing (n - k) rows and
    columns by static slices, the pivot row moved to the top by a mask; back substitution by a rolled loop."""
    n = M.shape[0]
    W, rows = jnp.concatenate([M, R], axis=1), []
    for k in range(n - 1):
        is_p = jnp.arange(n - k) == jnp.argmax(jnp.abs(W[:, 0]))
        pivot = jnp.sum(jnp.where(is_p[:, None], W, 0.0), axis=0)
        rest = jnp.where(is_p[:, None], W[0], W)[1:]
        W = rest[:, 1:] - (rest[:, 0] / pivot[0])[:, None] * pivot[None, 1:]
        rows.append(jnp.concatenate([jnp.zeros(k), pivot]))
    U = jnp.stack(rows + [jnp.concatenate([jnp.zeros(n - 1), W[0]])])

    def substitute(j, X):
        i = n - 1 - j
        return X.at[i].set((U[i, n:] - U[i, :n] @ X) / U[i, i])

    return jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(R))


def lu_scalarised(M, R):
    """linalg.lu_solve with every entry its own value (under vmap, its own batch vector): partial
    pivoting by selects, elimination and back substitution unrolled."""
    n, r = M.shape[0], R.shape[1]
    W = [[M[i, j] for j in range(n)] + [R[i, j] for j in range(r)] for i in range(n)]
    for k in range(n - 1):
        best, p = jnp.abs(W[k][k]), jnp.full(W[k][k].shape, k)
        for i in range(k + 1, n):
            better = jnp.abs(W[i][k]) > best
            best, p = jnp.where(better, jnp.abs(W[i][k]), best), jnp.where(better, i, p)
        pivot = list(W[k][k:])
        for i in range(k + 1, n):
            pivot = [jnp.where(p == i, w, v) for w, v in zip(W[i][k:], pivot, strict=True)]
        for i in range(k + 1, n):
            row = [jnp.where(p == i, w, v) for w, v in zip(W[k][k:], W[i][k:], strict=True)]
            W[i][k:] = [jnp.zeros_like(row[0])] + [
                v - row[0] / pivot[0] * w for v, w in zip(row[1:], pivot[1:], strict=True)
            ]
        W[k][k:] = pivot
    X = [None] * n
    for i in reversed(range(n)):
        rhs = W[i][n:]
        for j in range(i + 1, n):
            rhs = [v - W[i][j] * x for v, x in zip(rhs, X[j], strict=True)]
        X[i] = [v / W[i][i] for v in rhs]
    return jnp.stack([jnp.stack(x) for x in X])


def broyden_updates(steps: int):
    """continuation.first_increment's loop with a stand-in residual (F halves each step)."""

    def run(H, F):
        def step(c):
            z, F, H, k = c
            dz = -H @ F
            F_new = 0.5 * F
            Hy = H @ (F_new - F)
            d = dz @ Hy
            return z + dz, F_new, H + jnp.outer(dz - Hy, dz @ H) / jnp.where(d != 0, d, 1.0), k + 1

        return jax.lax.while_loop(lambda c: c[3] < steps, step, (F, F, H, 0))[0]

    return run


def measure(f, args, repeat):
    """Compile seconds, best µs per point, the outputs."""
    lowered = jax.jit(f).lower(*args)
    t = time.perf_counter()
    compiled = lowered.compile(CPU_COMPILER_OPTIONS)
    compile_s = time.perf_counter() - t
    out = jax.block_until_ready(compiled(*args))
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t)
    return {"compile_s": round(compile_s, 2), "us_per_point": round(best / B * 1e6, 2)}, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument(
        "--scalar-rhs", type=int, nargs="*", default=[2], help="right-hand side counts of the scalarised LU"
    )
    ap.add_argument("--out")
    args = ap.parse_args()

    params, loads = Params(m=MG / Params().g), zero_loads()
    rho = jnp.asarray(inputs(B))
    e = tj.solve(rho, params)
    z, t = jnp.concatenate([e.q, e.lam], axis=1), jnp.ones(B)
    ref = MODEL.reference(params, loads)

    def linearise(z, rho, t):
        return kkt.linearise(MODEL, False, z, (rho, *ref), (rho, params, loads), t)

    result = {"machine": machine(), "points": B, "converged": int(np.sum(np.asarray(e.status) == tj.Status.CONVERGED))}
    vmapped, (F, J, dF) = measure(jax.vmap(linearise), (z, rho, t), args.repeat)
    scalar, out = measure(scalarise(linearise, z[0], rho[0], t[0]), (z.T, rho.T, t), args.repeat)
    difference = max(float(jnp.max(jnp.abs(jnp.moveaxis(a, -1, 0) - b))) for a, b in zip(out, (F, J, dF), strict=True))
    result["linearisation"] = {"vmapped": vmapped, "scalarised": scalar, "max_abs_difference": difference}

    result["lu"] = {}
    rng = np.random.default_rng(0)
    kkt_like = rng.standard_normal((B, 24, 24))
    kkt_like[:, 18:, 18:] = 0.0  # the zero block of a KKT matrix (6 constraints)
    for n, M, counts in ((12, J, sorted({2, 13, *args.scalar_rhs})), (24, jnp.asarray(kkt_like), [2, 25])):
        for r in counts:
            R = jnp.broadcast_to(jnp.eye(n, r), (B, n, r)) + 0.1 * jnp.asarray(rng.standard_normal((B, n, 1)))
            forms, X = {}, None
            for name, solve in (("rolled", linalg.lu_solve), ("row_swaps", lu_row_swaps), ("unrolled", lu_unrolled)):
                forms[name], Y = measure(jax.vmap(solve), (M, R), args.repeat)
                X = Y if X is None else X
                forms[name]["max_abs_difference_to_rolled"] = float(jnp.max(jnp.abs(Y - X)))
            if n == 12 and r in args.scalar_rhs:
                forms["scalarised"], Y = measure(jax.vmap(lu_scalarised), (M, R), args.repeat)
                forms["scalarised"]["max_abs_difference_to_rolled"] = float(jnp.max(jnp.abs(Y - X)))
            result["lu"][f"n{n}_{r}_rhs"] = forms

    result["broyden_updates"] = {}
    for n, steps in ((12, 5), (24, 7)):
        H, F = jnp.asarray(rng.standard_normal((B, n, n))), jnp.asarray(rng.standard_normal((B, n)))
        result["broyden_updates"][f"n{n}_{steps}_steps"] = measure(
            jax.vmap(broyden_updates(steps)), (H, F), args.repeat
        )[0]
    emit(result, args.out)


if __name__ == "__main__":
    main()
