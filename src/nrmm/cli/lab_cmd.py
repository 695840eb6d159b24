"""``nrmm lab run``: run a test procedure or signal on a virtual cell, write a measurement table."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm lab`` (filled in with the virtual lab)."""
    lab = subparsers.add_parser("lab", help="the virtual battery test bench (PyBaMM)")
    lab.set_defaults(func=lambda args: lab.print_help() or 2)
