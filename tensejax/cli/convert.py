"""``tensejax convert``: structures from and to other tools' formats (:mod:`tensejax.structures.formats`)."""

from __future__ import annotations

import json
from pathlib import Path

from .common import InvalidInput, print_json

FORMATS = ("json", "matrices", "compas")


def _read(path: str, kind: str, one_based: bool):
    from ..structures import description, formats

    if kind == "json":
        return description.load(path)
    if kind == "compas":
        return formats.from_compas(path)
    try:
        d = json.loads(Path(path).read_text())
    except OSError as err:
        raise InvalidInput(f"cannot read {path!r}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise InvalidInput(f"{Path(path).name}: not valid JSON ({err.msg} at line {err.lineno})") from None
    if not isinstance(d, dict) or "nodes" not in d:
        raise InvalidInput("a matrices file is a JSON object with 'nodes' (3 x n) and 'bars', 'strings'")
    d = dict(d)
    d["one_based"] = bool(d.get("one_based", False)) or one_based
    try:
        return formats.from_matrices(**d)
    except TypeError as err:  # an unknown key
        raise InvalidInput(f"matrices file: {err}".replace("from_matrices() ", "")) from None


def _cmd_convert(args) -> int:
    from ..structures import formats

    s = _read(args.file, args.source, args.one_based)
    if args.to == "json":
        out = s.to_dict()
    elif args.to == "matrices":
        out = formats.to_matrices(s, one_based=args.one_based)
    else:
        out = formats.to_compas(s)
    print_json(out)
    return 0


def add_convert(sub) -> None:
    p = sub.add_parser(
        "convert",
        help="convert a structure from and to other tools' formats (matrices, COMPAS / JAX FDM networks)",
        description="Read a structure in one format and print it, as JSON, in another: 'json' (a tensejax "
        "description), 'matrices' (a JSON object with nodes 3 x n and bars, strings as index pairs or "
        "connectivity matrices, as TsgFEM, MOTES and tnsgrt hold them, and the keyword arguments of "
        "tensejax.structure.from_matrices: fixed, string_stiffness, string_EA, ...), 'compas' (the JSON of a "
        "compas Graph or a JAX FDM FDNetwork: edges become springs of stiffness q and rest length 0). "
        "Exit 0; 2: invalid file or a structure the target format cannot hold (one line saying why).",
    )
    p.add_argument("file", metavar="FILE", help="the structure file")
    p.add_argument("--from", dest="source", choices=FORMATS, default="json", help="its format (default json)")
    p.add_argument("--to", choices=FORMATS, default="json", help="the format to print (default json)")
    p.add_argument("--one-based", action="store_true", help="node indices of matrices count from 1 (MATLAB)")
    p.add_argument("--json", action="store_true", help="print one JSON object (what convert always prints)")
    p.set_defaults(run=_cmd_convert)
