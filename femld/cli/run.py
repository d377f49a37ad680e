"""``femld run | solve | validate``: the commands on one scene."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import SceneError
from ..scene import Scene
from .common import _interrupted, _load, _print_obs, _warn, _write_summary
from .recording import add_run_options, recording_reporters, run_recorded

__all__ = ["add_scene_commands", "cmd_run", "cmd_solve", "cmd_validate", "write_displacement"]


def cmd_run(args) -> int:
    from ..api import check_accuracy
    from ..simulation import Interrupted, NonFiniteError

    check_accuracy(args.accuracy, "--accuracy")
    scene = _load(args.scene)
    if args.dt is not None:
        from ..api import auto_dt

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
    for w in res.summary.get("warnings", []):
        # known only at the end (the others were printed at the start)
        if w.known_at == "end":
            _warn(w)
    if not args.quiet:
        s = res.summary
        print(f"{s['steps']} steps x ensemble {s['ensemble']} in {s['wall_s']:.2f} s")
        if "acceptance" in s:
            prop = f", {s['proposal']} proposal" if "proposal" in s else ""
            print(f"  acceptance: {s['acceptance']:.3f} (Metropolis{prop}; exact equilibrium)")
            for what in ("projection", "newton"):
                if s.get(f"{what}_failed") or s.get(f"{what}_irreversible"):
                    print(
                        f"  {what}: {s[f'{what}_failed']} solves failed, "
                        f"{s[f'{what}_irreversible']} did not return (rejected)"
                    )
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
    from ..reporters.vtu import write_vtu_frame

    written.append(write_vtu_frame(model, x, out / "displacement.vtu"))
    return written


def cmd_solve(args) -> int:
    from ..api import solve_scene

    scene = _load(args.scene)
    model = scene.compile()
    q, summary = solve_scene(scene, model=model, branch=args.branch)
    for w in summary.get("warnings", []):
        _warn(w)
    files = write_displacement(Path(args.out), model, q)
    summary["files"] = [f.name for f in files]
    dest = _write_summary(Path(args.out), summary)
    if not args.quiet:
        print(f"static equilibrium ({summary['solver']}), residual {summary['residual']:.3g}")
        lam, stable = summary["lowest_eigenvalue"], summary["stable"]
        if stable is None:
            print("  stability: not checked (too many DOFs for the dense eigensolve)")
        else:
            print(
                f"  {'stable' if stable else 'UNSTABLE'}: lowest tangent eigenvalue {lam:.6g}"
                + ("" if summary["branch"].startswith("as solved") else f"; {summary['branch']}")
            )
        _print_obs(summary)
        print(f"summary: {dest}")
        print("displacement: " + ", ".join(str(f) for f in files))
        if len(files) == 1:
            print("  (displacement.vtu needs meshio: pip install meshio (a dependency of femld))")
    return 0


def cmd_validate(args) -> int:
    from ..api import validate_scene

    scene = _load(args.scene)
    tty = sys.stderr.isatty()

    def progress(text: str) -> None:  # one line, overwritten, on a terminal only
        print(f"\r\033[Kfemld validate: {text} ...", end="", file=sys.stderr, flush=True)

    try:
        lines = validate_scene(scene, progress if tty else None)  # every check first
    finally:
        if tty:
            print("\r\033[K", end="", file=sys.stderr, flush=True)
    print(f"{args.scene}: valid")
    for line in lines:
        print("  " + line)
    return 0


def add_scene_commands(sub) -> None:
    """Add ``run``, ``solve`` and ``validate`` to the subparsers ``sub``."""
    text = "run a scene with thermal noise and write DIR/summary.json"
    r = sub.add_parser("run", help=text, description=text)
    r.add_argument("scene", help="scene YAML file")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no printout")
    r.add_argument("--dt", default=None, help="time step, or 'auto' for the recommended one")
    r.add_argument(
        "--accuracy",
        type=float,
        default=0.01,
        help="target relative accuracy of --dt auto, 0 < accuracy < 0.5",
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
    s.add_argument("scene", help="scene YAML file (the bath, if any, is ignored)")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.add_argument("--quiet", action="store_true", help="no printout")
    s.add_argument(
        "--branch",
        choices=("stable", "as-is"),
        default="stable",
        help="on an unstable equilibrium (e.g. the straight state past buckling) go on to the "
        "stable minimum (stable) or keep it with a warning (as-is)",
    )
    s.set_defaults(fn=cmd_solve)
    text = "check a scene and print what it would simulate"
    v = sub.add_parser("validate", help=text, description=text)
    v.add_argument("scene", help="scene YAML file")
    v.set_defaults(fn=cmd_validate)
