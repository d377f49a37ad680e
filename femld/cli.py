"""Command line: ``femld run | solve | validate | sweep | replay | export | resume | plot | view |
shear | network``.

Every bad scene or option ends with a one-paragraph message naming the field and the fix, exit
code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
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

__all__ = ["main", "run_command", "format_validation_error"]

_HINTS = {
    "greater_than": "give a positive value",
    "greater_than_equal": "give a value >= the bound",
    "missing": "add this key",
    "extra_forbidden": "remove it or check its spelling",
    "literal_error": "use one of the listed values",
    "union_tag_invalid": "use one of the listed types",
    "int_parsing": "give an integer",
    "float_parsing": "give a number",
    "too_short": "give more entries",
}


def format_validation_error(err: ValidationError) -> str:
    """One readable paragraph per pydantic error: ``field.path: message (fix)``."""
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-"))
        msg = e["msg"].removeprefix("Value error, ")
        hint = _HINTS.get(e["type"])
        parts.append(f"{loc or 'scene'}: {msg}" + (f" ({hint})" if hint else ""))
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


def cmd_run(args) -> int:
    from .simulation import NonFiniteError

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
    try:
        res = run_recorded(
            scene, recording_reporters(args, scene), progress=not args.quiet, warn=_warn
        )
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


def cmd_solve(args) -> int:
    from .api import solve_scene

    scene = _load(args.scene)
    _, summary = solve_scene(scene)
    dest = _write_summary(Path(args.out), summary)
    if not args.quiet:
        print(f"static equilibrium ({summary['solver']}), residual {summary['residual']:.3g}")
        _print_obs(summary)
        print(f"summary: {dest}")
    return 0


def cmd_validate(args) -> int:
    from .api import validate_scene

    scene = _load(args.scene)
    print(f"{args.scene}: valid")
    for line in validate_scene(scene):
        print("  " + line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="femld", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"femld {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene with thermal noise and write DIR/summary.json")
    r.add_argument("scene")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no printout")
    r.add_argument("--dt", default=None, help="time step, or 'auto' for the recommended one")
    r.add_argument("--accuracy", type=float, default=0.01, help="target of --dt auto")
    r.set_defaults(fn=cmd_run)
    add_run_options(r)
    s = sub.add_parser("solve", help="static equilibrium at zero temperature")
    s.add_argument("scene")
    s.add_argument("--out", required=True)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(fn=cmd_solve)
    v = sub.add_parser("validate", help="check a scene and print what it would simulate")
    v.add_argument("scene")
    v.set_defaults(fn=cmd_validate)
    from .sweep.cli import add_sweep_command

    add_sweep_command(sub)
    add_recording_commands(sub)
    from .networks.cli import add_network_commands

    add_network_commands(sub)
    return p


def run_command(fn, args) -> int:
    """Run one command with femld's error conventions.

    A bad scene or option prints one line naming the field and the fix and returns 2; a solve
    that does not converge (``RuntimeError``, e.g. ``femld.static.ConvergenceError``) returns
    1; an interrupt returns 130.  No traceback in any of these cases.
    """
    try:
        return fn(args)
    except ValidationError as e:
        print(f"femld: {format_validation_error(e)}", file=sys.stderr)
    except (SceneError, UnknownNameError, ValueError, OSError) as e:
        print(f"femld: {e}", file=sys.stderr)
    except RuntimeError as e:
        print(f"femld: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("femld: interrupted", file=sys.stderr)
        return 130
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(args.fn, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
