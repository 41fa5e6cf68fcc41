"""Argument types of the ``uamp`` commands: numbers in range, existing folders.

Each is an ``argparse`` ``type=`` callable; a bad value becomes the parser's one-line ``uamp: error: argument
--NAME: …`` (exit status 2) naming the allowed range.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (either bound optional)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be {_range(lo, hi)}, got {value}")
        return value

    return parse


def real(lo: float | None = None, *, above: float | None = None) -> Callable[[str], float]:
    """A finite number ``>= lo`` and/or ``> above`` (NaN and infinity are refused)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if lo is not None and value < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo:g}, got {value:g}")
        if above is not None and not value > above:
            raise argparse.ArgumentTypeError(f"must be > {above:g}, got {value:g}")
        return value

    return parse


def directory(text: str) -> str:
    """An existing folder (returned as given)."""
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a folder; give an existing directory")
    return text


def add_max_evaluations(parser: argparse.ArgumentParser, default: int) -> None:
    """``--max-evaluations N``: the planner refuses a search estimated to need more action evaluations
    (`uamp_drake.planner.Planner.estimate_evaluations`, an upper bound)."""
    parser.add_argument("--max-evaluations", type=integer(1), default=default, metavar="N",
                        help=f"refuse a planner search estimated to need more than N action evaluations (default "
                             f"{default:,}, minutes of planning; the estimate is an upper bound)")


def _range(lo: int | None, hi: int | None) -> str:
    if lo is not None and hi is not None:
        return f"between {lo} and {hi}"
    return f">= {lo}" if lo is not None else f"<= {hi}"


#: a random seed (numpy's generators take non-negative integers)
seed = integer(0)
