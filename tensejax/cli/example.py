"""``tensejax example``: print the description of a shipped example or of a generated structure (net, tower,
dome), to solve with ``--structure`` or edit."""

from __future__ import annotations

import inspect

from .common import finite_float, print_json

#: the generators of :mod:`tensejax.structures.generators` by name, and the shipped examples
GENERATORS = ("net", "tower", "dome")

#: what a generator's parameter that defaults to None stands for
NONE_MEANS = {"bar_length": "the drawn one", "twist": "90 + 180 / bars degrees, the Kenner prism's twist"}


def _generator(name: str):
    from ..structures import generators

    return getattr(generators, name)


def _cmd_example(args) -> int:
    from ..structures import description

    if args.name in GENERATORS:
        fn = _generator(args.name)
        given = {k: getattr(args, k) for k in inspect.signature(fn).parameters if getattr(args, k, None) is not None}
        s = fn(**given)  # ValueError (a bad size): exit 2 with its message
    else:
        s = description.load(args.name)
    print_json(s.to_dict())
    return 0


def _options(p, fn) -> None:
    """One option per parameter of the generator ``fn``: whole numbers for its sizes, numbers otherwise."""
    for name, param in inspect.signature(fn).parameters.items():
        default = param.default
        if isinstance(default, tuple):
            p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=finite_float, nargs=len(default),
                           metavar=("FX", "FY", "FZ"), help=f"(default {' '.join(map(str, default))})")  # fmt: skip
        elif isinstance(default, bool) or default is None or isinstance(default, float):
            p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=finite_float,
                           help=f"(default {NONE_MEANS[name] if default is None else default})")  # fmt: skip
        else:
            p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=int, help=f"(default {default})")


def add_example(sub) -> None:
    from ..structures import description

    p = sub.add_parser(
        "example",
        help="print a shipped example or a generated net, tower or dome as a structure description (JSON)",
        description="Print the JSON description of a structure: a shipped example (NAME one of "
        f"{', '.join(description.examples())}) or a generated one: 'net' (an m x n cable net, boundary fixed), "
        "'tower' (stacked Kenner prisms), 'dome' (a Geiger cable dome); `tensejax example NAME --help` lists a "
        "generator's parameters. Exit 0; 2: an unknown name or a bad parameter.",
    )
    names = p.add_subparsers(dest="name", required=True, metavar="NAME", parser_class=type(p))
    for name in GENERATORS:
        fn = _generator(name)
        q = names.add_parser(name, help=inspect.getdoc(fn).split(".")[0], description=inspect.getdoc(fn))
        _options(q, fn)
        q.add_argument("--json", action="store_true", help="print one JSON object (what example always prints)")
        q.set_defaults(run=_cmd_example)
    for name in description.examples():
        q = names.add_parser(name, help=f"the shipped example {name}")
        q.add_argument("--json", action="store_true", help="print one JSON object (what example always prints)")
        q.set_defaults(run=_cmd_example)
