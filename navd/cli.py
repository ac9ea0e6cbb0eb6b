"""``navd`` command line: one argparse entry point, one subcommand per module.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``main(args) -> int``; modules are imported only when their command runs, so a broken or
heavy module (matplotlib for plots) never slows down or breaks the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from navd import __version__

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "decode": ("navd.decode", "decode a raw byte file or a capture port to JSON Lines"),
    "run": ("navd.daemon", "run the navigation daemon (serial ports -> tracker -> outputs)"),
    "check-config": ("navd.config", "validate a configuration file and exit"),
    "status": ("navd.status", "watch a running daemon: solution, USBL fix, sensors, capture"),
    "simulate": ("navd.simulate.cli", "simulate a dive: truth + sensor captures"),
    "replay": ("navd.replay.cli", "replay a capture through the tracker (in process or via ptys)"),
    "import": ("navd.importer", "turn plain or timestamped serial logs into a navd capture"),
    "demo": ("navd.demo", "replay a bundled simulated dive into a real daemon"),
    "calibrate": ("navd.calibrate.cli", "calibrate the vehicle (DVL alignment and scale, "
                  "latencies, lever arms) from a dive's own fixes"),
    "report": ("navd.report.cli", "a dive's report as one self-contained HTML file"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``command``, only that command's module is imported
    and given its arguments (the others are listed by name and help, which is all the
    top-level help shows): a command does not pay for the imports of the others."""
    parser = argparse.ArgumentParser(prog="navd", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"navd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        if command is not None and name != command:
            continue
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            p.set_defaults(_unavailable=str(exc))
            continue
        module.add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # the command is the first word: the top level takes no option with a value
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else "")
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    if getattr(args, "_unavailable", None):
        print(f"navd {args.command}: not available: {args._unavailable}", file=sys.stderr)
        return 2
    module = importlib.import_module(args._module)
    rc: int = module.main(args)
    return rc


if __name__ == "__main__":
    sys.exit(main())
