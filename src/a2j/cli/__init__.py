"""The ``a2j`` command. Each subcommand lives in its own module of this package with
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; heavy imports
happen inside ``run`` so that ``a2j --help`` stays fast."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from a2j import __version__

# command name -> module in a2j.cli (a plain dict, no registry magic)
COMMANDS: dict[str, str] = {
    "demo": "demo",
    "synth": "synth",
    "data": "data",
    "train": "train",
    "test": "test",
    "evaluate": "evaluate",
    "compare": "compare",
    "predict": "predict",
    "export": "export",
    "benchmark": "benchmark",
    "live": "live",
    "convert-official": "convert_official",
    "weights": "weights",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="a2j",
        description="A2J: anchor-to-joint regression for 3D hand and body pose from one depth image.",
    )
    parser.add_argument("--version", action="version", version=f"a2j {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"a2j.cli.{module_name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into e.g. `head`, which closed early: stop quietly like other Unix tools.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        # User-facing errors carry their own message naming the file and field.
        print(f"a2j {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
