"""The command line's building blocks (a leaf module): a parser whose errors are one line,
and argparse types that name the option they check."""
from __future__ import annotations

import argparse
import math

LOG_LEVELS = ("debug", "info", "warning", "error")  # --log-level: what a process logs


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line that names the problem (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def int_at_least(name: str, low: int, why: str = ""):
    """An argparse type: an integer >= low, or a one-line error naming the option."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{name} must be at least {low}{why}, got {v}")
        return v
    return parse


def int_value(name: str):
    """An argparse type: any integer (RunConfig checks its range), or a one-line error."""
    def parse(text):
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
    return parse


def finite_float(name: str):
    """An argparse type: a finite number, or a one-line error naming the option."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return parse
