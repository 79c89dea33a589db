"""``capri``: the command line. Each subcommand lives in its own module.

A subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. User mistakes raise :class:`UsageError` (or ``ValueError`` from
validation) and end with exit code 2 and a one-line message, never a traceback.

The package's own subcommands are :data:`COMMANDS`; other installed packages add theirs
through the ``capri_gym.commands`` entry-point group (``name = "package.module"``): the
tuner's ``tune`` and ``transfer`` come that way from :mod:`tuning.commands`, so that
``capri_gym`` does not import ``tuning``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from types import ModuleType

__all__ = ["main", "UsageError", "COMMANDS", "ENTRY_POINT_GROUP", "subcommands"]

ENTRY_POINT_GROUP = "capri_gym.commands"
"""Entry-point group through which other packages add subcommands (``tune``, ``transfer``)."""

# name -> module implementing it (the package's own subcommands)
COMMANDS: dict[str, str] = {
    "info": "capri_gym.commands.info",
    "simulate": "capri_gym.commands.simulate",
    "rl": "capri_gym.commands.rl",
    "reproduce": "capri_gym.commands.reproduce",
    "bench": "capri_gym.commands.bench",
}


class UsageError(Exception):
    """A mistake in the user's input: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: exit 2, no traceback
        self.print_usage(sys.stderr)
        raise SystemExit(f"{self.prog}: error: {message}")


def subcommands() -> dict[str, ModuleType]:
    """name -> module of every subcommand: :data:`COMMANDS`, then the entry-point group's.

    Raises
    ------
    ValueError
        An entry point that reuses a name of :data:`COMMANDS`.
    """
    out = {name: importlib.import_module(module) for name, module in COMMANDS.items()}
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if ep.name in out:
            raise ValueError(f"entry point {ep.value!r} of group {ENTRY_POINT_GROUP} reuses the "
                             f"subcommand name {ep.name!r}; taken: {', '.join(out)}")
        out[ep.name] = ep.load()
    return out


def build_parser() -> argparse.ArgumentParser:
    """The ``capri`` parser with every registered subcommand (:func:`subcommands`)."""
    from capri_gym import __version__

    parser = _Parser(prog="capri", description="The Capri flexible-joint robot benchmark.")
    parser.add_argument("--version", action="version", version=f"capri-gym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, module in subcommands().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``capri`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
            return 2
        return int(exc.code or 0)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ValueError, FileNotFoundError) as exc:
        print(f"capri {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the checks before the work could not foresee (disk full, ...)
        where = f" {str(exc.filename)!r}" if exc.filename else ""
        print(f"capri {args.command}: error: cannot access{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # a command may say what was saved and how to go on
        print(f"capri {args.command}: interrupted{': ' + str(exc) if str(exc) else ''}", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
