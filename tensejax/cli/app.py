"""The ``tensejax`` command: the parser, the exit-code taxonomy and the entry point."""

from __future__ import annotations

import argparse
import json
import linecache
import os
import sys
import traceback

from .common import EXIT_INVALID, InvalidInput, Parser
from .convert import add_convert
from .design import add_design
from .example import add_example
from .forces import add_forces
from .modes import add_modes
from .selfstress import add_selfstress
from .solve import add_inverse, add_reproduce, add_solve
from .stiffness import add_map, add_stiffness
from .sweep import add_sweep
from .workspace import add_workspace

# one function per subcommand: it adds its parser to the sub-parsers and sets ``run``
COMMANDS = [
    add_solve,
    add_inverse,
    add_reproduce,
    add_stiffness,
    add_map,
    add_forces,
    add_workspace,
    add_design,
    add_selfstress,
    add_sweep,
    add_modes,
    add_convert,
    add_example,
]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tensejax",
        description="Statics of tensegrity mechanisms: the 3-PUPS of Arsenault and Gosselin. Exit codes: 0 done, "
        "2 invalid input (one line on stderr), 3 no admissible equilibrium, 1 internal error (a bug).",
    )
    parser.add_argument("--debug", action="store_true", help="print the traceback of an error (anywhere on the line)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv=None) -> int:
    from ..engine.cache import enable_persistent_cache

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


EXIT_INTERNAL = 1


def run(argv=None) -> int:
    """Run the command line ``argv`` and return its exit code: 2 and one line on stderr for invalid
    input (:func:`invalid_input`), 1 and one line saying it is a bug for any other error (``--debug``,
    anywhere on the line, adds the traceback)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args([a for a in argv if a != "--debug"])
        return args.run(args)
    except BrokenPipeError:
        raise  # stdout closed by the reader: main() exits quietly
    except Exception as err:
        if debug:
            traceback.print_exc()
        text = (str(err).strip().splitlines() or [type(err).__name__])[0]
        if invalid_input(err):
            print(f"error: {text}", file=sys.stderr)
            return EXIT_INVALID
        print(
            f"internal error, this is a bug (rerun with --debug for the traceback): {type(err).__name__}: {text}",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def invalid_input(err: Exception) -> bool:
    """Whether ``err`` is about input the user must change: :class:`InvalidInput` (command-line checks),
    an OSError on a file named on the command line, a file that is not valid JSON or UTF-8, or a
    ValueError raised by a ``raise`` statement of tensejax's own validation (DESIGN.md: input is checked
    in Python before tracing). A ValueError from anywhere else (jax, numpy, a builtin) is a bug."""
    if isinstance(err, (InvalidInput, OSError, json.JSONDecodeError, UnicodeDecodeError)):
        return True
    if not isinstance(err, ValueError) or err.__traceback__ is None:
        return False
    tb = err.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    module = tb.tb_frame.f_globals.get("__name__", "")
    line = linecache.getline(tb.tb_frame.f_code.co_filename, tb.tb_lineno).lstrip()
    return (module == "tensejax" or module.startswith("tensejax.")) and line.startswith("raise ")
