"""argparse types shared by the command-line tools: refuse a bad number at parse time, with the flag's name."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a whole number of 1 or more") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: 1 or more")
    return value


def unit_interval(text: str) -> float:
    """A fraction in [0, 1), e.g. an IoU threshold where 0 means off."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a number in [0, 1)") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text}: in [0, 1)")
    return value
