"""The docs and the program agree: every command shown in README.md and docs/*.md parses with
a2j's own parser, every training command resolves its config, every flag a synopsis names
exists, every flag of every command is documented, and every Python snippet compiles.
tests/test_docs_run.py runs the commands themselves (slow)."""

from __future__ import annotations

import contextlib
import io
import re

import pytest

from _docs import DOC_FILES, REPO, Command, all_commands, blocks, every_option, options, subparser
from a2j.cli import build_parser, main, parse_args

COMMANDS = all_commands()
A2J = [c for c in COMMANDS if c.a2j_argv() is not None and not c.synopsis]
SYNOPSES = [c for c in COMMANDS if c.a2j_argv() is not None and c.synopsis]


def test_the_docs_hold_the_commands_this_test_expects():
    assert len(A2J) >= 100 and len(SYNOPSES) >= 10
    files = {c.file for c in A2J}
    assert {"README.md", "docs/training.md", "docs/custom_data.md", "docs/evaluation.md"} <= files


def _parse(command: Command) -> str | None:
    """None when argparse accepts the command, else its message."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            parse_args(build_parser(), command.a2j_argv())  # as `a2j` parses it
    except SystemExit as exit_:
        if exit_.code:
            return err.getvalue().strip().splitlines()[-1]
    return None


@pytest.mark.parametrize("command", A2J, ids=[c.where for c in A2J])
def test_command_parses(command):
    assert _parse(command) is None, f"{command.where}: {command.code}: {_parse(command)}"


def _yaml_files(tmp_path):
    """The config files the docs show (a yaml block whose first line names it)."""
    for file in DOC_FILES:
        for block in blocks(file):
            name = re.match(r"# (\S+\.yaml)", block.text)
            if block.lang == "yaml" and name:
                (tmp_path / name.group(1)).write_text(block.text)


TRAIN = [c for c in A2J if c.a2j_argv()[:1] == ["train"] and "--resume" not in c.words
         and "--list-presets" not in c.words]


@pytest.mark.parametrize("command", TRAIN, ids=[c.where for c in TRAIN])
def test_training_command_resolves_its_config(command, tmp_path, monkeypatch, capsys):
    """Every key=value of a documented training command is a real config key with a valid value."""
    _yaml_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    argv = command.a2j_argv()
    code = main([*argv, "--print-config"] if "--print-config" not in argv else argv)
    assert code == 0, f"{command.where}: {command.code}: {capsys.readouterr().err.strip()}"


@pytest.mark.parametrize("command", SYNOPSES, ids=[c.where for c in SYNOPSES])
def test_synopsis_names_real_flags(command):
    parser, _ = subparser(build_parser(), command.a2j_argv())
    named = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", command.text.split(" # ")[0]))
    assert named - options(parser) == set(), f"{command.where}: {parser.prog} has no {named - options(parser)}"


_ALTERNATIVES = re.compile(r"(?<![\w-])(--[a-z][\w-]*)[ =]\[?([\w.-]+(?:\|[\w.-]+)+)")


def _choice_errors(command: Command) -> list[str]:
    """The values a synopsis offers (``--precision f32|bf16|int8``) that the flag does not take."""
    parser, _ = subparser(build_parser(), command.a2j_argv())
    actions = {o: a for a in parser._actions for o in a.option_strings}
    bad = []
    for flag, values in _ALTERNATIVES.findall(command.text.split(" # ")[0]):
        choices = getattr(actions.get(flag), "choices", None)
        if choices:
            bad += [f"{flag} {v}" for v in values.split("|") if v not in choices]
    return bad


@pytest.mark.parametrize("command", SYNOPSES, ids=[c.where for c in SYNOPSES])
def test_synopsis_offers_real_values(command):
    assert _choice_errors(command) == [], f"{command.where}: not accepted: {_choice_errors(command)}"


def test_a_wrong_value_in_a_synopsis_would_be_caught():
    """The control: the mutation the issue names (f32|fp16|int4) fails the check."""
    fake = Command("docs/deployment.md", 1, "a2j export CHECKPOINT --format onnx|openvino --precision f32|fp16|int4")
    assert _choice_errors(fake) == ["--precision fp16", "--precision int4"]


def test_every_flag_is_documented():
    text = "\n".join((REPO / f).read_text(encoding="utf-8") for f in DOC_FILES)
    missing = sorted(f"a2j {' '.join(cmd)} {flag}" for cmd, flag in every_option(build_parser())
                     if not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text))
    assert missing == [], "flags that no doc mentions: " + ", ".join(missing)


SNIPPETS = [b for f in DOC_FILES for b in blocks(f) if b.lang == "python"]


@pytest.mark.parametrize("block", SNIPPETS, ids=[f"{b.file}:{b.line}" for b in SNIPPETS])
def test_python_snippet_compiles(block):
    compile(block.text, f"{block.file}:{block.line}", "exec")


def test_a_removed_flag_would_be_caught():
    """The control: a command with a flag a2j does not have is refused by the same check."""
    fake = Command("README.md", 1, "a2j predict model.safetensors frames/ --out r/ --no-such-flag")
    assert "--no-such-flag" in _parse(fake)
