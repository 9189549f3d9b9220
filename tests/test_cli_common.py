"""The CLI's shared flags agree with the library they feed."""

from __future__ import annotations

from a2j.cli import common
from a2j.inference.predictor import BACKENDS


def test_backend_choices_are_the_predictors():
    # the CLI keeps its own copy (it builds without importing torch); both must name the same runtimes
    assert common.BACKENDS == BACKENDS
    args = common.backend().parse_args([])
    assert args.backend == "native"
