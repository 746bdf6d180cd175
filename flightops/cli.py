"""The ``flightops`` command line: one verb per module in :mod:`flightops.commands`.

Every verb module defines ``register(subparsers, common)``, which adds its parser (with
``common`` as a parent, for ``--json``) and sets ``func(args, console) -> int`` as the handler.
A :class:`~flightops.errors.FlightopsError` becomes one line on stderr and its exit code; the
user never sees a traceback for a mistake of theirs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flightops import __version__
from flightops.console import Console
from flightops.errors import FlightopsError

#: The verbs, in the order ``flightops --help`` lists them.
COMMAND_MODULES = (
    "flightops.commands.plan",
    "flightops.commands.sim",
    "flightops.commands.fly",
    "flightops.commands.review",
    "flightops.commands.log",
    "flightops.commands.demo",
    "flightops.commands.montecarlo",
    "flightops.commands.control",
    "flightops.commands.vehicle",
    "flightops.commands.identify",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightops",
        description="Plan a risk-aware 3D coverage mission, fly it (simulator, Crazyflie or PX4), log it, review it.",
    )
    parser.add_argument("--version", action="version", version=f"flightops {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true",
                        help="print the figures as one JSON object on stdout (human text goes to stderr)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["fly"]:
        from flightops.commands.fly import join_link_words

        argv = join_link_words(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    console = Console(as_json=getattr(args, "json", False))
    try:
        return int(args.func(args, console) or 0)
    except FlightopsError as exc:
        print(f"flightops {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"flightops {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
