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
