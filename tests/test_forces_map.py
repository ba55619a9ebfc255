"""Allowable loads over a slice of the Cartesian workspace (``tensejax.slices.force_map``): every pose of
the map must equal ``tensejax forces`` run on that pose alone, for both criteria.

Shapes are chosen to reuse the compiled solvers of tests/test_loads.py: batches of 48 rows (12 x 4
directions; the map in chunks of 48) with the default f_max and resolution, and one compiled
inverse-statics shape (``POSE_CHUNK``) for every slice.
"""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from tensejax import Params, inverse
from tensejax.analyses.limit import SMOOTH_LIMITS
from tensejax.cli import run
from tensejax.models import pups3_closed as closed
from tensejax.slices import force_map

Z = 2.0
RUN_HERE = "<!-- run by tests/test_forces_map.py -->"
RES = 1e-4  # the default resolution: the map and a lone pose bracket the same limit to within it


@pytest.fixture(scope="module", params=["exact", "paper"])
def fmap(request):
    return force_map(Z, 3, n_v1=12, n_v2=4, criterion=request.param, chunk=48)


def _cli(capsys, argv):
    assert run(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_poses_are_the_closed_form_inverse(fmap):
    """Without gravity the inverse statics are Eqs. 26-28; outside the workspace everything is NaN."""
    X, Y = np.meshgrid(fmap.x, fmap.y)
    poses = np.stack([X, Y, np.full_like(X, Z)], axis=-1).reshape(-1, 3)
    expected = np.asarray(jax.vmap(closed.inverse, (0, None))(poses, Params().L)).reshape(X.shape + (3,))
    inside = fmap.inside
    assert 2 <= inside.sum() < inside.size  # poses on both sides of the slice boundary
    np.testing.assert_allclose(fmap.rho[inside], expected[inside], atol=1e-9)
    in_range = np.all((expected >= 1.5) & (expected <= 3.0), axis=-1)
    np.testing.assert_array_equal(inside, in_range)
    for a in (fmap.payload, fmap.weakest, fmap.weakest_direction[..., 0], fmap.forces.max_force[..., 0, 0]):
        assert np.all(np.isnan(a[~inside])) and np.all(np.isfinite(a[inside]))


def test_summary_is_the_minimum_of_the_set(fmap):
    f = fmap.forces.max_force[fmap.inside]
    np.testing.assert_array_equal(fmap.weakest[fmap.inside], f.min(axis=(1, 2)))
    v1, v2 = fmap.weakest_direction[fmap.inside].T
    i1 = [int(np.argmin(np.abs(fmap.forces.v1 - a))) for a in v1]
    i2 = [int(np.argmin(np.abs(fmap.forces.v2 - b))) for b in v2]
    np.testing.assert_array_equal(f[np.arange(len(f)), i1, i2], fmap.weakest[fmap.inside])


def test_map_equals_forces_on_each_pose_alone(fmap, capsys):
    """Acceptance: at every pose inside, `tensejax forces --rho` (the set) and `--direction 0 -pi/2` (the
    payload) run on that pose alone give the map's values."""
    c = fmap.forces.criterion
    for iy, ix in zip(*np.nonzero(fmap.inside), strict=True):
        rho = [repr(float(r)) for r in fmap.rho[iy, ix]]
        alone = _cli(capsys, ["forces", "--rho", *rho, "--n-v1", "12", "--n-v2", "4", "--criterion", c, "--json"])
        np.testing.assert_allclose(alone["max_force"], fmap.forces.max_force[iy, ix], rtol=0, atol=RES)
        assert alone["reason"] == fmap.forces.reason[iy, ix].tolist()
        down = ["--direction", "0", repr(-np.pi / 2)]
        alone = _cli(capsys, ["forces", "--rho", *rho, *down, "--criterion", c, "--json"])
        assert alone["max_force"] == pytest.approx(fmap.payload[iy, ix], abs=RES)


def test_cli_map_json_and_plot(tmp_path, capsys):
    """`tensejax forces --map` writes the keys of the issue (N x N, null outside); the one pose of a 1 x 1
    map is the slice's centre on the Z axis, where the 120 deg symmetry makes the set repeat every
    third of a turn in v1 (47 + 1 directions: the compiled shape of the 12 x 4 runs)."""
    out, fig = tmp_path / "map.json", tmp_path / "map.png"
    argv = ["forces", "--map", "--z", str(Z), "--n", "1", "--n-v1", "47", "--n-v2", "1", "--json", str(out)]
    assert run([*argv, "--plot", str(fig)]) == 0
    assert "1/1 poses inside" in capsys.readouterr().out  # with --json FILE the summary is still printed
    d = json.loads(out.read_text())
    assert {"x", "y", "payload", "weakest", "weakest_direction"} <= set(d)
    assert np.shape(d["payload"]) == np.shape(d["weakest"]) == (1, 1) and np.shape(d["weakest_direction"]) == (1, 1, 2)
    assert d["x"] == d["y"] == [0.0]
    assert fig.stat().st_size > 0
    centre = force_map(Z, 1, n_v1=47, n_v2=1, chunk=48)
    assert d["payload"][0][0] == centre.payload[0, 0] and d["weakest"][0][0] == centre.weakest[0, 0]


@pytest.mark.parametrize(
    "argv",
    [
        ["forces", "--map"],  # no --z
        ["forces", "--map", "--z", "2", "--rho", "2", "2", "2"],
        ["forces", "--map", "--z", "2", "--n", "0"],
        ["forces", "--map", "--z", "9"],  # above the actuator range
    ],
)
def test_cli_map_invalid_input_exits_2(argv, capsys):
    assert run(argv) == 2
    assert capsys.readouterr().err.startswith("error:")


def guide_example() -> str:
    """The example of docs/forces.md marked ``RUN_HERE`` (tests/test_docs.py leaves it to this file)."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "forces.md").read_text(encoding="utf-8")
    return page.split(RUN_HERE, 1)[1].split("```python\n", 1)[1].split("\n```", 1)[0]


def test_payload_is_differentiable_in_L():
    """The guide's example (docs/forces.md, run here so that its program compiles once in the suite): the
    payload at one pose as a smooth root (``limit_load``: Newton on the KKT system extended by the limiting
    condition, here a fold: the reduced Hessian's determinant), differentiated through the inverse statics
    to the pose (solved eagerly, made differentiable by ``statics.differentiable``) and
    jax.lax.custom_root, against central differences of the same root (h = 1e-5: truncation ~h^2, the roots
    converged to ~1e-12). Its value lies in the bracket of allowable_forces."""
    ns = {"__name__": "__main__"}
    exec(compile(guide_example(), "docs/forces.md", "exec"), ns)
    assert ns["x"].tolist() == [1.1133576903, 0.0, Z]  # a pose of the 3 x 3 map; its payload limit is a fold
    assert ns["reason"] in SMOOTH_LIMITS
    guess, f = ns["guess"], ns["value_and_slope"]  # one program for the value and the derivative
    at = lambda L: f(L, inverse(ns["x"], Params(L=L)))  # noqa: E731
    L0, h = 0.5**0.5, 1e-5
    value, grad = (float(v) for v in at(L0))
    assert (value, grad) == (float(ns["value"]), float(ns["slope"]))
    assert guess <= value <= guess + RES
    fd = (float(at(L0 + h)[0]) - float(at(L0 - h)[0])) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-5)
