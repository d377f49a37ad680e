"""Command line: ``femld run | solve | validate | sweep | replay | export | resume | plot | view |
shear | network``.

Every bad scene or option ends with a one-paragraph message naming the field and the fix, exit
code 2 and no traceback; output paths are checked before any work starts.  A run stopped by
``SIGINT`` or ``SIGTERM`` writes its partial summary (``"error": "interrupted ..."``) unless
``--no-partial`` is given and exits with 130 or 143; output cut off by a closed pipe
(``femld validate scene.yaml | head``) ends quietly with 141.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading
from pathlib import Path

from pydantic import ValidationError

from . import __version__
from .recording_cli import (
    add_recording_commands,
    add_run_options,
    recording_reporters,
    run_recorded,
)
from .registry import UnknownNameError
from .scene import Scene, SceneError

__all__ = ["main", "run_command", "format_validation_error", "check_output_path", "check_outputs"]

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

_HINTS = {
    "greater_than": "give a positive value",
    "greater_than_equal": "give a value >= the bound",
    "missing": "add this key",
    "extra_forbidden": "remove it or check its spelling",
    "literal_error": "use one of the listed values",
    "union_tag_invalid": "use one of the listed types",
    "int_parsing": "give an integer",
    "float_parsing": "give a number",
    "finite_number": "give a finite number; .inf and .nan are not accepted",
    "too_short": "give more entries",
}


_SUBFIELD = re.compile(r"^(filaments|bath|drag|supports|loads)\b[\[.\s]")


def format_validation_error(err: ValidationError) -> str:
    """One readable paragraph per pydantic error: ``field.path: message (fix)``."""
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-"))
        msg = e["msg"].removeprefix("Value error, ")
        hint = _HINTS.get(e["type"])
        # a message that starts with the field below ``loc`` continues its path
        sep = "." if loc and _SUBFIELD.match(msg) else ": "
        parts.append(f"{loc or 'scene'}{sep}{msg}" + (f" ({hint})" if hint else ""))
    return "invalid scene: " + "; ".join(parts)


def _load(path: str) -> Scene:
    p = Path(path)
    if not p.exists():
        raise SceneError(f"scene file {path!r} does not exist")
    return Scene.from_yaml(p)


def _write_summary(out: Path, summary: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    dest = out / "summary.json"
    tmp = dest.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    tmp.replace(dest)
    return dest


def _print_obs(summary: dict) -> None:
    for k, v in summary["observables"].items():
        sem = v["sem"]
        rel = f"  ({100 * sem / abs(v['mean']):.2f} %)" if sem and v["mean"] else ""
        sem_s = "n/a" if sem is None else f"{sem:.6g}"
        print(f"  {k}: {v['mean']:.6g} +/- {sem_s}{rel}")


def _warn(text: str) -> None:
    print(f"femld: warning: {text}", file=sys.stderr)


def _checkpoint_hint(reporters) -> str:
    from .checkpoint import CheckpointReporter

    for r in reporters:
        if isinstance(r, CheckpointReporter) and r.written:
            return (
                f"\n  checkpoint of step {r.written[-1]} in {r.path}: continue with "
                f"`femld resume {r.path}`"
            )
    return ""


def _interrupted(
    e, out: Path, args, reporters=(), what: str = "partial summary", hint: str = ""
) -> int:
    """Report an interrupted run: write its partial summary unless --no-partial."""
    code = 128 + e.signum
    hint = _checkpoint_hint(reporters) + hint
    if getattr(args, "no_partial", False):
        print(f"femld: {e}; nothing written (--no-partial){hint}", file=sys.stderr)
        return code
    dest = _write_summary(out, {**e.result.summary, "error": str(e)})
    print(f"femld: {e}\n  {what} written to {dest}{hint}", file=sys.stderr)
    return code


def cmd_run(args) -> int:
    from .api import check_accuracy
    from .simulation import Interrupted, NonFiniteError

    check_accuracy(args.accuracy, "--accuracy")
    scene = _load(args.scene)
    if args.dt is not None:
        from .api import auto_dt

        if args.dt == "auto":
            scene = auto_dt(scene, accuracy=args.accuracy)
        else:
            try:
                dt = float(args.dt)
            except ValueError:
                raise SceneError(f"--dt {args.dt!r}: give a number or 'auto'") from None
            d = scene.to_dict()
            d.setdefault("integrator", {"type": "euler-maruyama"})["dt"] = dt
            scene = Scene.model_validate(d)
        if not args.quiet:
            print(f"dt = {scene.integrator.dt:.6g} ({scene.integrator.type})")
    reporters = recording_reporters(args, scene)
    try:
        res = run_recorded(scene, reporters, progress=not args.quiet, warn=_warn)
    except Interrupted as e:
        return _interrupted(e, Path(args.out), args, reporters)
    except NonFiniteError as e:
        dest = _write_summary(Path(args.out), {**e.result.summary, "error": str(e)})
        print(f"femld: {e}\n  partial summary written to {dest}", file=sys.stderr)
        return 1
    dest = _write_summary(Path(args.out), res.summary)
    if not args.quiet:
        s = res.summary
        print(f"{s['steps']} steps x ensemble {s['ensemble']} in {s['wall_s']:.2f} s")
        if "acceptance" in s:
            print(f"  acceptance: {s['acceptance']:.3f} (Metropolis; exact equilibrium)")
        _print_obs(s)
        print(f"summary: {dest}")
    return 0


def write_displacement(out: Path, model, q) -> list[Path]:
    """``out/displacement.npz`` (reduced ``q``, full ``x``, node coordinates ``X`` and the DOF
    map) and, where meshio is installed, ``out/displacement.vtu`` (the deformed mesh with the
    fields of :mod:`femld.reporters.vtu`).  Returns the paths written."""
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    q = np.asarray(q, float)
    x = model.full(q[None, :])[0]
    el = model.elements
    node_filament = np.zeros(len(model.X), np.int64)
    for i, m in enumerate(model.filaments):
        node_filament[m.nodes] = i
    npz = out / "displacement.npz"
    P = model.P.tocsr()
    np.savez(
        npz,
        q=q,
        x=x,
        X=model.X,
        u=x[
            np.arange(len(model.X))[:, None] * model.node_dofs
            + np.asarray(el.translation_dofs)[None, :]
        ],
        node_dofs=np.int64(model.node_dofs),
        translation_dofs=np.asarray(el.translation_dofs, np.int64),
        rotation_dofs=np.asarray(el.rotation_dofs, np.int64),
        element_nodes=np.asarray(model.element_nodes, np.int64),
        element_dofs=np.asarray(model.dofmap, np.int64),
        # x = P q + x0, P as CSR arrays (scipy.sparse.csr_matrix((data, indices, indptr), shape))
        P_data=P.data,
        P_indices=P.indices,
        P_indptr=P.indptr,
        P_shape=np.asarray(P.shape, np.int64),
        x0=model.x0,
        filament_ids=np.array([m.id for m in model.filaments]),
        node_filament=node_filament,
    )
    written = [npz]
    try:
        import meshio  # noqa: F401
    except ImportError:
        return written
    from .reporters.vtu import write_vtu_frame

    written.append(write_vtu_frame(model, x, out / "displacement.vtu"))
    return written


def cmd_solve(args) -> int:
    from .api import solve_scene

    scene = _load(args.scene)
    model = scene.compile()
    q, summary = solve_scene(scene, model=model)
    files = write_displacement(Path(args.out), model, q)
    summary["files"] = [f.name for f in files]
    dest = _write_summary(Path(args.out), summary)
    if not args.quiet:
        print(f"static equilibrium ({summary['solver']}), residual {summary['residual']:.3g}")
        _print_obs(summary)
        print(f"summary: {dest}")
        print("displacement: " + ", ".join(str(f) for f in files))
        if len(files) == 1:
            print("  (displacement.vtu needs meshio: pip install 'femld[record]')")
    return 0


def cmd_validate(args) -> int:
    from .api import validate_scene

    scene = _load(args.scene)
    lines = validate_scene(scene)  # every check first: "valid" only when all passed
    print(f"{args.scene}: valid")
    for line in lines:
        print("  " + line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="femld",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"femld {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    text = "run a scene with thermal noise and write DIR/summary.json"
    r = sub.add_parser("run", help=text, description=text)
    r.add_argument("scene")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no printout")
    r.add_argument("--dt", default=None, help="time step, or 'auto' for the recommended one")
    r.add_argument(
        "--accuracy",
        type=float,
        default=0.01,
        help="target relative accuracy of --dt auto, 0 < accuracy < 0.5 (0.01)",
    )
    r.add_argument(
        "--no-partial",
        action="store_true",
        help="on SIGINT/SIGTERM write nothing (default: the partial summary, marked 'error')",
    )
    r.set_defaults(fn=cmd_run)
    add_run_options(r)
    text = (
        "static equilibrium at zero temperature: DIR/summary.json, DIR/displacement.npz, "
        "DIR/displacement.vtu"
    )
    s = sub.add_parser("solve", help="static equilibrium at zero temperature", description=text)
    s.add_argument("scene")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.add_argument("--quiet", action="store_true", help="no printout")
    s.set_defaults(fn=cmd_solve)
    text = "check a scene and print what it would simulate"
    v = sub.add_parser("validate", help=text, description=text)
    v.add_argument("scene")
    v.set_defaults(fn=cmd_validate)
    from .sweep.cli import add_sweep_command

    add_sweep_command(sub)
    add_recording_commands(sub)
    from .networks.cli import add_network_commands

    add_network_commands(sub)
    return p


# -- output paths ------------------------------------------------------------------------------
#: the output paths of each command: (argument, flag, "dir" or "file")
OUTPUTS: dict[str, list[tuple[str, str, str]]] = {
    "run": [
        ("out", "--out", "dir"),
        ("rerun", "--rerun", "file"),
        ("checkpoint", "--checkpoint", "file"),
    ],
    "solve": [("out", "--out", "dir")],
    "sweep": [("out", "--out", "dir")],
    "shear": [("out", "--out", "dir")],
    "replay": [("out", "--out", "dir")],
    "export": [("vtu", "--vtu", "dir")],
    "resume": [("out", "--out", "dir"), ("rerun", "--rerun", "file")],
    "network": [("out", "--out", "file")],
}


def check_output_path(path, flag: str, kind: str = "dir") -> Path:
    """Refuse an output path that cannot be written (before any work is done): a directory
    (``kind="dir"``) where a file is, or below one; a file where a directory is; a location
    that is not writable.  Nothing is created."""
    p = Path(path)
    if kind == "dir" and p.exists() and not p.is_dir():
        raise SceneError(
            f"{flag} {path}: this is an existing file, not a directory; give a directory path "
            "(it is created when missing)"
        )
    if kind == "file" and p.is_dir():
        raise SceneError(f"{flag} {path}: this is a directory; give a file path")
    parent = p if kind == "dir" else p.parent
    a = parent
    while not a.exists() and a != a.parent:
        a = a.parent
    if a.exists() and not a.is_dir():
        raise SceneError(
            f"{flag} {path}: {a} is a file, so no directory can be created under it; choose "
            "another path or move the file"
        )
    if a.exists() and not os.access(a, os.W_OK | os.X_OK):
        raise SceneError(f"{flag} {path}: {a} is not writable; choose a directory you can write to")
    if p.is_file() and not os.access(p, os.W_OK):
        raise SceneError(f"{flag} {path}: the file is not writable; choose another path")
    return p


def check_outputs(args, command: str | None) -> None:
    """:func:`check_output_path` for every output path ``args`` gives (see :data:`OUTPUTS`)."""
    for attr, flag, kind in OUTPUTS.get(command or "", []):
        value = getattr(args, attr, None)
        if isinstance(value, str | os.PathLike) and str(value):
            check_output_path(value, flag, kind)


# -- signals and pipes -------------------------------------------------------------------------
def _install_sigterm():
    """Turn SIGTERM into :class:`femld.simulation.Terminated` (main thread only); returns the
    previous handler to restore, or None."""
    from .simulation import Terminated

    if threading.current_thread() is not threading.main_thread():
        return None
    pid = os.getpid()

    def _term(signum, frame):  # noqa: ARG001
        if os.getpid() != pid:  # a forked child: die as SIGTERM says
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated()

    try:
        return signal.signal(signal.SIGTERM, _term)
    except (ValueError, OSError):  # pragma: no cover - exotic platforms
        return None


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at devnull so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def run_command(fn, args) -> int:
    """Run one command with femld's error conventions.

    A bad scene, option or output path prints one line naming the field and the fix and
    returns 2; a solve that does not converge (``RuntimeError``, e.g.
    ``femld.static.ConvergenceError``) returns 1; an interrupt returns 130 (``SIGINT``) or 143
    (``SIGTERM``); a closed output pipe returns 141 quietly.  No traceback in any of these
    cases.
    """
    command = getattr(args, "command", None) or getattr(fn, "__name__", "").removeprefix("cmd_")
    old = _install_sigterm()
    try:
        check_outputs(args, command)
        code = fn(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _silence_stdout()
        return 128 + signal.SIGPIPE
    except ValidationError as e:
        print(f"femld: {format_validation_error(e)}", file=sys.stderr)
    except (SceneError, UnknownNameError, ValueError, OSError) as e:
        print(f"femld: {e}", file=sys.stderr)
    except OverflowError as e:
        print(
            f"femld: a number overflowed ({e}); a scene value is out of range: check the "
            "magnitudes of the times, materials and loads",
            file=sys.stderr,
        )
    except MemoryError:
        print(
            "femld: out of memory; lower run.ensemble, raise run.sample_every or shorten "
            "run.t_end (`femld validate` prints the run's memory estimate)",
            file=sys.stderr,
        )
        return 1
    except RuntimeError as e:
        print(f"femld: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        signum = int(getattr(e, "signum", signal.SIGINT))
        print(f"femld: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        return 128 + signum
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(args.fn, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
