"""argparse helpers shared by the commands: `type=` checks (a bad value is argparse's usage error, exit 2)
and the help formatter that states defaults."""
from __future__ import annotations

import argparse


def non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:  # also rejects NaN
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


class DefaultsFormatter(argparse.HelpFormatter):
    """States an option's default after its help, unless the help already says it or there is none to
    state (None, False, an empty list): argparse's ArgumentDefaultsHelpFormatter adds "(default: None)"
    even after a help that explains what None means."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, argparse.SUPPRESS) or default == []
                or action.option_strings == []):
            return text
        return f"{text} (default: %(default)s)"
