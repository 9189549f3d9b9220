"""The CLI's shared flags agree with the library they feed."""

from __future__ import annotations

import pytest

from a2j.cli import common
from a2j.runtime.registry import BACKENDS


def test_backend_flag_takes_every_registered_runtime():
    parser = common.backend()
    for name in ("native", "auto", *BACKENDS):
        assert parser.parse_args(["--backend", name]).backend == name
    with pytest.raises(SystemExit):
        parser.parse_args(["--backend", "eager"])  # the registry's name is torch
    args = common.backend().parse_args([])
    assert args.backend == "native"


@pytest.mark.parametrize(("command", "shown"), [
    ("synth", "--out DIR"), ("export", "--out FILE"), ("convert-official", "--out FILE"),
    ("test", "--checkpoint CHECKPOINT")])
def test_usage_shows_required_flags_as_required(command, shown, capsys):
    from a2j.cli import main

    assert main([command, "--help"]) == 0
    usage = " ".join(capsys.readouterr().out.split("\n\n")[0].split())
    assert f" {shown} " in f"{usage} " and f"[{shown}]" not in usage, usage
