"""The command line: ``missionplan SUBCOMMAND ...`` (also ``python -m missionplan``).

Exit codes: 0 success, 1 the job ran but failed (e.g. a flight not verified),
2 bad input (a clear one-line error naming file and field, no traceback),
130 interrupted.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import pkgutil
import sys
from pathlib import Path

import missionplan.cli as commands
from missionplan import __version__
from missionplan.core.errors import CommandError, InputError


def _command_index() -> dict[str, tuple[str, str]]:
    """{subcommand NAME: (module name, HELP)}, read from the sources without importing them.

    Importing a command pulls in its library (scikit-learn, pymavlink, ...); reading NAME and HELP
    with ``ast`` keeps ``missionplan --help`` and every other command's start-up fast.
    """
    index: dict[str, tuple[str, str]] = {}
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name == "main":
            continue
        src = Path(commands.__path__[0], f"{info.name}.py")
        consts: dict[str, str] = {}
        try:
            tree = ast.parse(src.read_text(encoding="utf-8"))
        except (OSError, SyntaxError):
            consts = {}
        else:
            for node in tree.body:
                if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                        and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
                    consts[node.targets[0].id] = node.value.value
        index[consts.get("NAME", info.name)] = (info.name, consts.get("HELP", ""))
    return index


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; subcommand ``only`` (or every one, when None) gets its full arguments."""
    parser = argparse.ArgumentParser(
        prog="missionplan",
        description="Plan multi-UAV searches (GMM-RHC), export MAVLink missions, upload and fly them.",
    )
    parser.add_argument("--version", action="version", version=f"missionplan {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in _command_index().items():
        p = sub.add_parser(name, help=help_text or None, description=help_text or None)
        if only is None or name == only:
            mod = importlib.import_module(f"{commands.__name__}.{module}")
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(chosen if chosen in _command_index() else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"missionplan {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except CommandError as exc:
        print(f"missionplan {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"missionplan {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
