"""``g1stack robot …``: placeholder until the sim area registers info/view/render."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    subparsers.add_parser("robot", help="the G1 model: joint table, viewer, offscreen render")
