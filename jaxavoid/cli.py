"""The ``jaxavoid`` command line.

Each sub-command lives in its own module under ``jaxavoid/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a function of the parsed
arguments returning an exit code; what the commands share is in ``commands/common.py`` (no
``register``). Heavy modules are imported inside the commands, so a command whose optional
dependency is missing does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import commands
from .errors import JaxavoidError


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxavoid`` parser with every sub-command of :mod:`jaxavoid.commands` registered."""
    return _parser_and_commands()[0]


def command_parsers() -> dict[str, argparse.ArgumentParser]:
    """Sub-command name -> its parser, as :func:`build_parser` registers them."""
    return _parser_and_commands()[1]


def _parser_and_commands() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parser = argparse.ArgumentParser(
        prog="jaxavoid",
        description="Batch trajectory optimisation for indoor UAV obstacle avoidance.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser, dict(sub.choices)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except JaxavoidError as e:
        print(f"jaxavoid {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
