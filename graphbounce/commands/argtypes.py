"""argparse value types shared by the command line (numbers with their allowed range, ports).

Each raises ``argparse.ArgumentTypeError`` with the expected kind of value, which the parser prints as one
usage-error line (exit 1). Imports nothing heavy: ``--help`` stays instant.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable


def int_at_least(minimum: int, what: str) -> Callable[[str], int]:
    """argparse type: an integer >= ``minimum``, with ``what`` ("non-negative", "positive") in the message."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {value}")
        return value

    return parse


def _finite(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a {what} number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a {what} number, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (a tolerance, a duration in s, a speed factor)."""
    value = _finite(text, "positive")
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (a wait in s, a rate in Hz where 0 means off)."""
    value = _finite(text, "non-negative")
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text}")
    return value


def port(text: str) -> int:
    """argparse type: a TCP port number, 1..65535."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 1..65535, got {text!r}")
    return value


non_negative_int = int_at_least(0, "non-negative")  # seeds, domain ids
positive_int = int_at_least(1, "positive")  # counts, sizes
