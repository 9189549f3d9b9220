"""The ``a2j`` command. Each subcommand lives in its own module of this package with
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; heavy imports
happen inside ``run`` so that ``a2j --help`` stays fast."""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from concurrent.futures.process import BrokenProcessPool

from a2j import __version__, signals
from a2j.cli.heartbeat import Heartbeat

# command name -> module in a2j.cli (a plain dict, no registry magic)
COMMANDS: dict[str, str] = {
    "demo": "demo",
    "synth": "synth",
    "data": "data",
    "train": "train",
    "test": "test",
    "folds": "folds",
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
    from a2j.cli.common import usage_formatter

    parser = argparse.ArgumentParser(
        prog="a2j",
        description="A2J: anchor-to-joint regression for 3D hand and body pose from one depth image.",
        epilog="exit status: 0 done, 1 the machine failed (disk full, permission, missing device) or "
               "`a2j data check` found problems, 2 bad input (the message names the file), 130 interrupted "
               "(Ctrl-C), 143 terminated (SIGTERM; both save first, as at a Ctrl-C)",
    )
    parser.add_argument("--version", action="version", version=f"a2j {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"a2j.cli.{module_name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           parents=[make() for make in getattr(module, "PARENTS", ())])
        module.add_arguments(p)
        p.formatter_class = usage_formatter(p.formatter_class)
        p.set_defaults(_run=module.run)
    return parser


# A missing optional package -> the extra of pyproject.toml that installs it.
_EXTRAS = {"onnx": "onnx", "onnxruntime": "onnx", "onnxscript": "onnx", "openvino": "openvino", "nncf": "openvino",
           "tensorboard": "tensorboard", "pyrealsense2": "realsense", "pyk4a": "k4a", "rerun": "viewer",
           "zstd": "stream"}

# Bad input (exit 2): our own refusals, plus the OSErrors a user's path argument causes (a folder
# where a file is expected, a file where a folder is). Every other OSError is the machine (exit 1).
_BAD_INPUT = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, FileExistsError)


def _name(args: argparse.Namespace) -> str:
    """The command as typed: ``data check``, ``benchmark model``, ``train``."""
    sub = next((getattr(args, k) for k in ("data_command", "benchmark") if getattr(args, k, None)), None)
    return f"{args.command} {sub}" if sub else str(args.command)


def error_line(err: BaseException) -> str:
    """One line for ``err``: the path and the reason for a system OSError, else its message."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        where = f"{err.filename}" + (f" -> {err.filename2}" if err.filename2 is not None else "")
        text = f"{where}: {err.strerror}"
    else:
        text = str(err) or type(err).__name__
        if "Original Traceback (most recent call last)" in text:
            # torch re-raises a DataLoader worker's error with the worker's traceback as its message:
            # keep the worker's own last line, which is our message naming the frame file
            last = text.rstrip().splitlines()[-1]
            text = last.split(": ", 1)[1] if last.startswith(f"{type(err).__name__}: ") else last
    return " ".join(text.split("\n")).strip()


_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+$")  # argparse's negative numbers: values, not options


def _unknown_option(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[str, str] | None:
    """(the command as typed, the first word of ``argv`` written as an option that its command takes in
    no spelling, abbreviations included), or None. Looked for before argparse runs, which would name a
    missing required option first and hide the typo that caused it (`--ovewrite` for `--overwrite`)."""
    words, command = list(argv), []
    while True:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        pick = next((i for i, w in enumerate(words) if subs and w in subs[0].choices), None)
        if pick is None or any(w.startswith("-") for w in words[:pick]):
            break
        command.append(words[pick])
        parser, words = subs[0].choices[words[pick]], words[pick + 1:]
    if not command:
        return None
    known = list(parser._option_string_actions)
    for word in words:
        if word == "--":
            break
        if not word.startswith("-") or word == "-" or _NUMBER.match(word):
            continue
        key = word.split("=", 1)[0]
        if key not in known and not (key.startswith("--") and any(k.startswith(key) for k in known)):
            return " ".join(command), key
    return None


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``argv`` parsed as ``a2j`` does: argparse, then the words it could not place. A positional after
    an option (`a2j predict M --out o frames/`, `a2j live M --source folder frames/`) is left over
    when an optional positional before it took nothing: ``merge_either`` places it. ``key=value``
    words after an option with an optional value (`--resume optim.epochs=40`) are overrides. A usage
    error is one line, ``a2j CMD: error: ...``, and SystemExit(2)."""
    from a2j.cli.common import is_override, merge_either

    typo = _unknown_option(parser, sys.argv[1:] if argv is None else list(argv))
    if typo is not None:
        print(f"a2j {typo[0]}: error: unrecognized arguments: {typo[1]}", file=sys.stderr)
        raise SystemExit(2)
    args, extra = parser.parse_known_args(argv)
    spill = any(entry[3] for entry in getattr(args, "_either", None) or ())
    words = [w for w in extra if spill and not w.startswith("-") and not is_override(w)]
    extra = [w for w in extra if w not in words]
    if extra and getattr(args, "command", None) is None:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        if extra and not (hasattr(args, "overrides") and all(map(is_override, extra))):
            # argparse says this on the top-level parser ("a2j: error:"); it is the command's word
            unknown = [w for w in extra if not (hasattr(args, "overrides") and is_override(w))]
            raise ValueError(f"unrecognized arguments: {' '.join(unknown)}")
        if extra:
            args.overrides = [*args.overrides, *extra]
        if getattr(args, "command", None) is not None:
            merge_either(args, words)
    except ValueError as err:
        print(f"a2j {_name(args)}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    return args


def main(argv: list[str] | None = None) -> int:
    """Run ``a2j`` with ``argv``; returns the exit status: 0 done, 1 a failure of the machine
    (disk full, permission, read-only file system, missing device or package), 2 bad input
    (the one-line message names the file and what is wrong), 130 interrupted (Ctrl-C), 143
    terminated (SIGTERM, handled as Ctrl-C). A bug keeps its traceback."""
    parser = build_parser()
    try:
        args = parse_args(parser, argv)
    except SystemExit as exit_:  # argparse: 2 for a usage error, 0 for --help / --version
        return exit_.code if isinstance(exit_.code, int) else 2
    if args.command is None:
        parser.print_help()
        return 0
    signals.install()
    try:
        with Heartbeat(f"a2j {_name(args)}", enabled=not (getattr(args, "no_progress", False)
                                                         or getattr(args, "quiet", False))):
            return int(args._run(args) or 0)
    except KeyboardInterrupt:
        what = "terminated (SIGTERM)" if signals.exit_status() == 143 else "interrupted"
        print(f"\na2j {_name(args)}: {what}", file=sys.stderr)
        return signals.exit_status()
    except BrokenPipeError:
        # Output piped into e.g. `head`, which closed early: stop quietly like other Unix tools.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except SystemExit as exit_:  # a nested parser (a2j benchmark model) refused its arguments
        return exit_.code if isinstance(exit_.code, int) else 2
    except ModuleNotFoundError as err:  # an optional dependency (onnx, pyrealsense2, ...) is missing
        if (err.name or "a2j").split(".")[0] == "a2j":
            raise  # a module of a2j itself: a bug, keep the traceback
        top = (err.name or "").split(".")[0]
        extra = _EXTRAS.get(top)
        hint = f"pip install 'a2j[{extra}]'" if extra else "see the optional extras in README"
        print(f"a2j {_name(args)}: error: needs the Python package {err.name!r}, which is not installed ({hint})",
              file=sys.stderr)
        return 1
    except _BAD_INPUT as err:
        print(f"a2j {_name(args)}: error: {error_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"a2j {_name(args)}: error: {error_line(err)}", file=sys.stderr)
        return 1
    except BrokenProcessPool:  # a worker process died (kill -9, most often the out-of-memory killer)
        print(f"a2j {_name(args)}: error: a worker process was killed, most likely for memory: run again with "
              "fewer --workers (what was written is kept, and the same command goes on from there)",
              file=sys.stderr)
        return 1
    except RuntimeError as err:
        if isinstance(err.__cause__, OSError):  # e.g. ImageNet weights offline: the machine, said in one line
            print(f"a2j {_name(args)}: error: {error_line(err)}", file=sys.stderr)
            return 1
        raise  # torch's own errors keep their traceback


if __name__ == "__main__":
    raise SystemExit(main())
