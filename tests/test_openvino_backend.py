"""Runs tests/openvino_backend_cases.py in its own pytest process (see that file's docstring for why),
its fast cases with the fast suite and its slow ones with the slow set; a failure shows the cases'
own report."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("openvino")

CASES = Path(__file__).with_name("openvino_backend_cases.py")


@pytest.mark.parametrize("marks", ["not slow", pytest.param("slow", marks=pytest.mark.slow)])
def test_openvino_backend_cases(marks: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", "-m", marks,
                           str(CASES)], capture_output=True, text=True, cwd=CASES.parent.parent)
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-2000:]
    print(proc.stdout.strip().splitlines()[-1])
