"""The commands and code blocks of README.md and docs/*.md, as the docs tests read them.

A command is a line of a fenced block (untyped, ``bash``, ``sh`` or ``console``) that starts with
a program a user runs (``a2j``, ``python -m ...``, ``pip``, ``torchrun``, ...); a trailing ``\\``
joins the next line. Output lines shown in blocks (``a2j predict: error: ...``) are not commands.
A *synopsis* (``a2j predict CHECKPOINT INPUT... [--dataset DATASET]``) names the flags of a
command without being runnable.
"""

from __future__ import annotations

import argparse
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC_FILES = ("README.md", *sorted(f"docs/{p.name}" for p in (REPO / "docs").glob("*.md")))

_START = re.compile(r"^(a2j|python3?|pip|torchrun|srun|bash|aws|du|tensorboard)\s|^R=")
_OUTPUT = re.compile(r"^a2j [\w -]+: ")  # "a2j predict: error: ..." is what a command printed
_SHELL_LANGS = ("", "bash", "sh", "console")


@dataclass(frozen=True)
class Block:
    file: str
    line: int  # 1-based line of the opening fence
    lang: str
    text: str


@dataclass(frozen=True)
class Command:
    file: str
    line: int
    text: str  # as written (continuations joined), comments included

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"

    @property
    def words(self) -> list[str]:
        return shlex.split(self.text, comments=True)

    @property
    def shell(self) -> str:
        """The command as bash should run it: as written, without its trailing comment."""
        quote = None
        for i, ch in enumerate(self.text):
            if quote:
                quote = None if ch == quote else quote
            elif ch in "'\"":
                quote = ch
            elif ch == "#" and (i == 0 or self.text[i - 1].isspace()):
                return self.text[:i].rstrip()
        return self.text

    @property
    def code(self) -> str:
        """The command without its trailing comment."""
        return shlex.join(self.words)

    @property
    def synopsis(self) -> bool:
        unquoted = re.sub(r"'[^']*'|\"[^\"]*\"", "", self.text.split(" # ")[0])
        return any(mark in unquoted for mark in ("[", "|", "...", "…"))

    def a2j_argv(self) -> list[str] | None:
        """The arguments after ``a2j`` (also of ``torchrun ... -m a2j`` and ``srun ... a2j``), else None."""
        words = self.words
        if "&&" in words or ";" in words:  # the README's install line: its last part is a2j
            words = words[len(words) - words[::-1].index("&&"):] if "&&" in words else words
        if words[:1] == ["a2j"]:
            return words[1:]
        if words[:1] in (["torchrun"], ["python"]) and "-m" in words:
            i = words.index("-m")
            return words[i + 2:] if words[i + 1] == "a2j" else None
        if words[:1] == ["srun"] and "a2j" in words:
            return words[words.index("a2j") + 1:]
        return None


def blocks(file: str) -> list[Block]:
    out, lines = [], (REPO / file).read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        fence = re.match(r"^```(\w*)\s*$", lines[i])
        if fence:
            end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
            out.append(Block(file, i + 1, fence.group(1), "\n".join(lines[i + 1:end]) + "\n"))
            i = end
        i += 1
    return out


def commands(file: str) -> list[Command]:
    out = []
    for block in blocks(file):
        if block.lang not in _SHELL_LANGS:
            continue
        rows = block.text.splitlines()
        i = 0
        while i < len(rows):
            line, first = rows[i].strip(), i
            while line.endswith("\\") and i + 1 < len(rows):
                i += 1
                line = line[:-1].rstrip() + " " + rows[i].strip()
            i += 1
            if _START.match(line) and not _OUTPUT.match(line):
                out.append(Command(file, block.line + 1 + first, line))
    return out


def all_commands() -> list[Command]:
    return [c for f in DOC_FILES for c in commands(f)]


def subparser(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The (sub)parser ``argv`` selects (``data check``, ``benchmark model``) and the rest of ``argv``."""
    while argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or argv[0] not in subs[0].choices:
            break
        parser, argv = subs[0].choices[argv[0]], argv[1:]
    return parser, argv


def options(parser: argparse.ArgumentParser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings}


def every_option(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """(command words, option string) of every long option of every (sub)command."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from every_option(sub, (*prefix, name))
        else:
            yield from ((prefix, o) for o in action.option_strings if o.startswith("--") and o != "--help")
