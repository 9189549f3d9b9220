"""A command silent for longer than the heartbeat's interval says it is still working, on standard
error; one that prints keeps the clock reset; --no-progress turns the lines off."""

from __future__ import annotations

import time

import pytest

import a2j.cli.weights as weights
from a2j.cli import main
from a2j.cli.heartbeat import Heartbeat


def test_a_silent_command_gets_a_line_every_interval(monkeypatch, capsys) -> None:
    monkeypatch.setenv("A2J_HEARTBEAT_S", "0.3")
    monkeypatch.setattr(weights, "run", lambda args: time.sleep(1.15) or 0)
    assert main(["weights"]) == 0
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.startswith("a2j weights: still working (")]
    assert 2 <= len(lines) <= 4 and captured.out == ""


def test_output_resets_the_clock_and_the_streams_come_back(monkeypatch, capsys) -> None:
    import sys

    before = (sys.stdout, sys.stderr)
    with Heartbeat("a2j x", interval=0.3):
        for _ in range(8):
            print("working on it")
            time.sleep(0.1)
    assert (sys.stdout, sys.stderr) == before
    captured = capsys.readouterr()
    assert captured.out.count("working on it") == 8 and "still working" not in captured.err


@pytest.mark.parametrize("flag", ["--no-progress"])
def test_no_progress_turns_it_off(monkeypatch, capsys, flag) -> None:
    import a2j.cli.synth as synth

    monkeypatch.setenv("A2J_HEARTBEAT_S", "0.2")
    monkeypatch.setattr(synth, "run", lambda args: time.sleep(0.7) or 0)
    assert main(["synth", "--dataset", "nyu", "--frames", "1", flag, "--out", "unused"]) == 0
    assert "still working" not in capsys.readouterr().err
