"""argparse ``type=`` converters shared by every command (argparse names the option in its exit-2 line)."""

from __future__ import annotations

import argparse

__all__ = ["positive_int", "positive_float", "non_negative_float"]


def positive_int(text: str) -> int:
    """argparse ``type=``: an integer >= 1 (argparse names the option in its exit-2 line)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _finite(text: str, *, zero: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not ((value >= 0 if zero else value > 0) and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number {'>=' if zero else '>'} 0, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse ``type=``: a finite number > 0."""
    return _finite(text, zero=False)


def non_negative_float(text: str) -> float:
    """argparse ``type=``: a finite number >= 0."""
    return _finite(text, zero=True)
