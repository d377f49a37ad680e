"""Command line: ``femld run | solve | validate | sweep | replay | export | resume | plot | view |
shear | network | rheology``.

Every bad scene or option ends with a one-paragraph message naming the field and the fix, exit
code 2 and no traceback; output paths are checked before any work starts.  A run stopped by
``SIGINT`` or ``SIGTERM`` writes its partial summary (``"error": "interrupted ..."``) unless
``--no-partial`` is given and exits with 130 or 143; output cut off by a closed pipe
(``femld validate scene.yaml | head``) ends quietly with 141.

The command line is the top layer: it imports the library, and no library module imports it.
One module per command group: :mod:`.run` (run, solve, validate), :mod:`.recording` (replay,
export, resume, plot, view), :mod:`.sweep` (sweep), :mod:`.network` (shear, network) and
:mod:`.rheology` (rheology); the conventions they share are in :mod:`.common`.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

from .._version import __version__
from ..errors import SceneError
from ..threads import ENV, SINGLE_THREAD_MAX_DOFS, parse_threads
from .common import (
    OUTPUTS,
    _interrupted,
    _load,
    _print_obs,
    _write_summary,
    check_output_path,
    check_outputs,
    format_validation_error,
    run_command,
)
from .network import add_network_commands
from .recording import add_recording_commands
from .rheology import add_rheology_command
from .run import add_scene_commands, cmd_run, cmd_solve, cmd_validate, write_displacement

__all__ = [
    "main",
    "build_parser",
    "run_command",
    "format_validation_error",
    "check_output_path",
    "check_outputs",
    "cmd_run",
    "cmd_solve",
    "cmd_validate",
    "write_displacement",
    "OUTPUTS",
    "_interrupted",
    "_load",
    "_print_obs",
    "_write_summary",
]

#: ``femld --help``: what the program is, in plain text
DESCRIPTION = (
    "Finite-element Langevin dynamics of semiflexible filaments and networks:\n"
    "thermal runs, static solves, parameter sweeps and shear of YAML scenes."
)
EPILOG = """\
typical use:
  femld validate scene.yaml           check a scene, print time scales and a recommended dt
  femld run scene.yaml --out DIR      thermal run; DIR/summary.json
  femld solve scene.yaml --out DIR    zero-temperature equilibrium; DIR/summary.json,
                                      DIR/displacement.npz and DIR/displacement.vtu
  femld COMMAND --help                options of one command

exit codes: 0 done, 1 the run failed (non-finite state, no convergence), 2 bad scene or
option, 130/143 interrupted (SIGINT/SIGTERM), 141 output pipe closed."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="femld",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"femld {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_scene_commands(sub)
    from .sweep import add_sweep_command  # lazily: `python -m femld.cli.sweep` runs it

    add_sweep_command(sub)
    add_recording_commands(sub)
    add_network_commands(sub)
    add_rheology_command(sub)
    p.commands = sub.choices  # name -> the subcommand's parser (its usage answers its errors)
    _one_style(p.commands)
    return p


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's default in its help, ``(default: X)``, where it has one worth showing
    (not None, not a flag's False) and the help does not already say it."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        d = action.default
        if (
            action.option_strings
            and not any(d is v for v in (None, False, argparse.SUPPRESS))  # 0 is shown
            and "default" not in text
        ):
            shown = " ".join(map(str, d)) if isinstance(d, (list, tuple)) else d
            text += f" (default: {shown})"
        return text


#: reST roles of the docstrings the descriptions are cut from: :mod:`x`, :func:`~a.b`
_ROLE = re.compile(r":(?:mod|func|class|meth|attr|data):`~?([^`]+)`")


#: the commands that run work, each with ``--threads N`` (the one thread policy)
_WORKING = ("run", "solve", "validate", "sweep", "resume", "shear", "rheology")


def _one_style(commands: dict) -> None:
    """One placeholder per kind of output path (``DIR``, ``FILE``), the defaults in the help
    and plain text in every description (docstrings' reST markup stripped), whichever module
    added the command."""
    for name, parser in commands.items():
        parser.formatter_class = _HelpFormatter
        if name in _WORKING:
            parser.add_argument(
                "--threads",
                default=None,
                metavar="N",
                help=f"BLAS threads of every step and solve (default: ${ENV}, else 1 up to "
                f"{SINGLE_THREAD_MAX_DOFS} free DOFs and the BLAS default above); sweep "
                "tasks carry it to their workers",
            )
        kinds = {attr: kind for attr, _, kind in OUTPUTS.get(name, [])}
        for action in parser._actions:
            if action.dest in kinds and action.option_strings:
                action.metavar = "DIR" if kinds[action.dest] == "dir" else "FILE"
        if parser.description:
            parser.description = _ROLE.sub(r"\1", parser.description).replace("``", "")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # answered with the subcommand's usage (its options), not the top-level one
        sub = parser.commands.get(args.command, parser)
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    try:  # the thread setting is checked before any work, like the scene
        if getattr(args, "threads", None) is not None:
            # through the environment: every run of the command, and the sweep's worker
            # processes on this machine, read it (femld.threads)
            os.environ[ENV] = str(parse_threads(args.threads, "--threads"))
        elif os.environ.get(ENV, "").strip():
            parse_threads(os.environ[ENV])
    except SceneError as e:
        print(f"femld: {e}", file=sys.stderr)
        return 2
    return run_command(args.fn, args)
