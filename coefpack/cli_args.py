"""Argument types shared by every ``coefpack`` subcommand (the ground floor: imports no part of coefpack).

The subcommands live beside their subject (``pipeline/``, ``panel/``, ``vpp/``) and are
registered by :mod:`coefpack.pipeline.cli`; their argument types live here so that no
subcommand imports back from the module that loads it.
"""

from __future__ import annotations

import argparse
import math


def finite_float(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """An argparse type for the subcommands: a finite float, optionally inside ``[lo, hi]``
    (``(lo, hi]`` with ``lo_open``); anything else is a usage error (exit 2, one line)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, not {text}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, not {text}")
        below = lo is not None and (value < lo or (lo_open and value == lo))
        above = hi is not None and value > hi
        if below or above:
            low = "-inf" if lo is None else f"{lo:g}"
            high = "inf" if hi is None else f"{hi:g}"
            raise argparse.ArgumentTypeError(f"must lie in {'(' if lo_open else '['}{low}, {high}], not {text}")
        return value
    return parse


def positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1 (anything else is a usage error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, not {text}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text}")
    return value
