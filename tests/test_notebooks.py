"""The research notebooks: they execute top to bottom without error (nbclient, a fresh kernel each, sharing
the session's compilation cache with the tests: conftest.py), every figure they
make is shown as an inline PNG, in the committed outputs and when executed here, and they use tensejax's public API
only.

Rules, checked on the code cells (turned into Python by IPython's input transformer, so magics are allowed):

- A cell *makes a figure* when it calls a function of ``tensejax.plot`` other than ``save`` (each returns a new
  matplotlib Figure) or a pyplot constructor (``figure``, ``subplots``, ``subplot_mosaic``), under whatever names
  they were imported (``from tensejax import plot``, ``import tensejax as tj`` then ``tj.plot.f``,
  ``from tensejax.plot import f``, ``import matplotlib.pyplot as plt``). Such a cell must leave an ``image/png``
  output. The first code cell runs ``%matplotlib inline``, which makes the kernel display every figure a cell
  leaves open even where a headless environment sets MPLBACKEND=Agg. A cell should not end with a bare ``fig``
  (that displays the figure twice).
- No underscore names: no attribute ``x._name`` (dunders aside), no ``from tensejax... import _name``, no
  ``import tensejax._module``. The rule cannot tell whose object an attribute belongs to, so it forbids them all,
  namedtuple's ``_replace`` and ``_asdict`` included: build a new ``tj.Params(m=...)`` instead, or add what is
  missing to the public API.
"""

import ast
import pathlib

import nbformat
import pytest
from IPython.core.inputtransformer2 import TransformerManager
from nbclient import NotebookClient
from nbformat.v4 import new_code_cell, new_notebook

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
PYPLOT_FIGURES = {"matplotlib.pyplot.figure", "matplotlib.pyplot.subplots", "matplotlib.pyplot.subplot_mosaic"}


def _trees(nb) -> list[tuple[int, ast.Module]]:
    """(cell index, parsed Python) of every code cell."""
    to_python = TransformerManager().transform_cell
    return [(i, ast.parse(to_python(c.source))) for i, c in enumerate(nb.cells) if c.cell_type == "code"]


def _aliases(trees) -> dict[str, str]:
    """Every name an import binds anywhere in the notebook, mapped to the dotted path it stands for."""
    names = {}
    for _, tree in trees:
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    names[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
            elif isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    names[a.asname or a.name] = f"{node.module}.{a.name}"
    return names


def _dotted(node, aliases) -> str | None:
    """The full dotted path of a name or attribute chain rooted at an imported name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name) and node.id in aliases:
        return ".".join([aliases[node.id], *reversed(parts)])
    return None


def figure_cells(nb) -> list[int]:
    """Indices of the code cells that make a figure (the module docstring's rule)."""
    trees = _trees(nb)
    aliases = _aliases(trees)
    out = []
    for i, tree in trees:
        calls = {_dotted(n.func, aliases) for n in ast.walk(tree) if isinstance(n, ast.Call)} - {None}
        if any((c.startswith("tensejax.plot.") and c != "tensejax.plot.save") or c in PYPLOT_FIGURES for c in calls):
            out.append(i)
    return out


def private_names(nb) -> list[str]:
    """Every underscore name a notebook references (the module docstring's rule), as 'cell i: name'."""
    found = []
    for i, tree in _trees(nb):
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Attribute):
                names = [node.attr]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "tensejax":
                names = [*node.module.split("."), *(a.name for a in node.names)]
            elif isinstance(node, ast.Import):
                names = [p for a in node.names if a.name.split(".")[0] == "tensejax" for p in a.name.split(".")]
            found += [f"cell {i}: {n}" for n in names if n.startswith("_") and not n.endswith("__")]
    return found


def images(cell) -> int:
    return sum("image/png" in o.get("data", {}) for o in cell.get("outputs", []))


def missing_images(nb) -> list[int]:
    return [i for i in figure_cells(nb) if images(nb.cells[i]) == 0]


def test_notebooks_exist():
    names = {p.stem for p in NOTEBOOKS}
    assert {"01_reproduce_paper", "02_stiffness", "03_allowable_forces", "04_workspace", "05_design"} <= names


def test_rules_catch_what_they_should():
    """The checks above on a notebook written to break them (so that they can fail)."""
    sources = [
        "%matplotlib inline\nimport tensejax as tj\nimport matplotlib.pyplot as plt\nfrom tensejax import plot as P",
        "fig = P.mechanism_3d(eq, params=p)",
        "fig = tj.plot.fig8_actuator_workspace(0.7)",
        "fig, ax = plt.subplots()",
        "P.save(fig, 'a.png')\nx = tj.design._as_design(d)",
        "from tensejax.design import _chunks\nq = tj.Params()._replace(m=1.0)\nsize = x.__len__()",
    ]
    nb = new_notebook(cells=[new_code_cell(s) for s in sources])
    assert figure_cells(nb) == [1, 2, 3]
    assert private_names(nb) == ["cell 4: _as_design", "cell 5: _chunks", "cell 5: _replace"]
    nb.cells[2].outputs = [nbformat.v4.new_output("display_data", data={"image/png": "", "text/plain": ""})]
    assert missing_images(nb) == [1, 3]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_outputs(path):
    """The committed notebook was executed (every code cell has outputs recorded) and shows every figure."""
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert "%matplotlib inline" in code[0].source, "the first code cell must run %matplotlib inline"
    assert all(c.execution_count is not None for c in code), "commit the notebook executed, with its outputs"
    assert not missing_images(nb), f"cells that make a figure but show none: {missing_images(nb)}"
    assert not private_names(nb)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)  # nbclient replaces each cell's committed outputs by its own
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    assert not missing_images(nb), f"cells that make a figure but show none when executed: {missing_images(nb)}"
