"""argparse value types shared by every process's command line."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

N = TypeVar("N", int, float)


def parsed(text: str, convert: Callable[[str], N], expected: str) -> N:
    """``convert(text)``, or argparse's error ``expected EXPECTED, got 'TEXT'``."""
    try:
        return convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None


def _finite(text: str) -> float:
    value = parsed(text, float, "a number")
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (speeds, timeouts)."""
    value = _finite(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (optional waits, 0 meaning none)."""
    value = _finite(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (counts)."""
    value = parsed(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


class RobotsAction(argparse.Action):
    """``--robot ID``, repeatable: ``robots`` gets every ID in order and ``robot`` the first,
    so a process that takes one robot reads ``args.robot`` as before, and a host of several
    (``robot-agent``, ``robot-guard`` with ``--robot`` repeated) reads ``args.robots``."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> None:
        robots = [*(getattr(namespace, "robots", None) or []), str(values)]
        namespace.robots = robots
        setattr(namespace, self.dest, robots[0])
