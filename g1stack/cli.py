"""The single ``g1stack`` command. Each area contributes its subcommands through ``register``.

Area CLI modules must stay light at import time (no mujoco, torch or onnxruntime at module level) so that
``g1stack --help`` is instant and ``g1stack ctl`` on the robot never loads training code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from g1stack.cli_format import HelpFormatter, run_main
from g1stack.version import __version__

__all__ = ["AREAS", "HelpFormatter", "build_parser", "main"]

# area name → module with `register(subparsers)`; order is the order of `g1stack --help`.
AREAS: dict[str, str] = {
    "assets": "g1stack.assets_cli",
    "robot": "g1stack.sim.cli",
    "sim": "g1stack.hw_drivers.serve_cli",  # `sim serve --transport dds`: the simulated G1 as a robot on the network
    "motion": "g1stack.train.motion.cli",
    "train": "g1stack.train.cli",  # registers `train` and `export`
    "eval": "g1stack.train.eval_cli",
    "hw": "g1stack.hw_drivers.cli",
    "deploy": "g1stack.deploy.cli",  # registers `deploy`, `ctl` and `log`
    "view": "g1stack.sim.view.cli",  # the live 3D view in a browser
    "policy": "g1stack.deploy.importers.cli",  # `policy import|declare|fetch`: other stacks' policies
    "bench": "g1stack.bench_cli",
    "completion": "g1stack.completion_cli",  # `completion bash|zsh`: the shell completion script
}


# HelpFormatter lives in g1stack.cli_format (a leaf the areas import); the name stays importable from here for one
# release (0.2 drops it).


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="g1stack",
        formatter_class=HelpFormatter,
        description=(
            "g1stack: train motion-imitation policies for the Unitree G1 in MuJoCo, export them to ONNX with\n"
            "their observation/action contract, and run them on the robot through one controller daemon.\n\n"
            "Run `g1stack COMMAND --help` for the options of each command."
        ),
        epilog="First time here? `g1stack assets install` fetches the official G1 model (~19 MB).",
    )
    parser.add_argument("--version", action="version", version=f"g1stack {__version__}")
    subparsers = parser.add_subparsers(dest="area", metavar="COMMAND", required=True)
    for module_name in AREAS.values():
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
