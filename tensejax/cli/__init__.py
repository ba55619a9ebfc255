"""The ``tensejax`` command. Every subcommand has --help, --json, the paper's parameters as defaults,
exit 2 with a one-line message on invalid input, and exit 3 when no stable equilibrium is found.

One module per group of subcommands; each exposes ``add_<name>(sub)``, listed in ``app.COMMANDS``."""

from .app import build_parser, main, run
from .common import EXIT_INVALID, EXIT_NO_EQUILIBRIUM, InvalidInput

__all__ = ["EXIT_INVALID", "EXIT_NO_EQUILIBRIUM", "InvalidInput", "build_parser", "main", "run"]
