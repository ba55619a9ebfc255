"""The ``tensejax`` command: the parser, the exit-code taxonomy and the entry point."""

from __future__ import annotations

import argparse
import os
import sys

from .common import EXIT_INVALID, InvalidInput, Parser
from .design import add_design
from .forces import add_forces
from .solve import add_inverse, add_reproduce, add_solve
from .stiffness import add_map, add_stiffness
from .workspace import add_workspace

# one function per subcommand: it adds its parser to the sub-parsers and sets ``run``
COMMANDS = [add_solve, add_inverse, add_reproduce, add_stiffness, add_map, add_forces, add_workspace, add_design]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tensejax", description="Statics of tensegrity mechanisms: the 3-PUPS of Arsenault and Gosselin."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv=None) -> int:
    from ..cache import enable_persistent_cache

    enable_persistent_cache()  # compiled solvers survive between invocations (TENSEJAX_NO_CACHE=1: off)
    try:
        try:
            code = run(argv)
        except SystemExit as done:  # --help: flush below like any other output
            code = done.code
        sys.stdout.flush()
    except BrokenPipeError:  # stdout piped into a command that stopped reading (head): quiet, exit 1
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the flush at exit must not fail again
        code = 1
    sys.exit(code)


def run(argv=None) -> int:
    """Run the command line ``argv`` and return its exit code."""
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except InvalidInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_INVALID
    except ValueError as err:  # raised by validation before tracing
        print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
        return EXIT_INVALID
