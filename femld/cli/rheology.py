"""Command ``femld rheology``: the viscoelastic spectrum G'(omega), G''(omega) of a network.

``femld rheology SCENE --omega 1e2:1e6:9 --amplitude 1e-3 --out DIR`` imposes ``gamma(t) =
gamma_0 sin(omega t)`` through the Lees--Edwards offset of a periodic scene (``model.periodic``)
or through the plate of a ``model.shear`` scene, runs whole cycles after the transient and
writes ``DIR/moduli.csv`` and ``DIR/moduli.json`` (columns ``omega, G_storage, G_loss,
G_storage_sem, G_loss_sem, method``) and ``DIR/moduli.png`` (log-log, 1 SE error bars).
``--subtraction`` runs each member twice, at ``+gamma_0`` and ``-gamma_0`` with the same
noise, and projects the half difference: the thermal stress cancels, the error bars shrink
10-20x on thermal networks.  ``--burn-in T`` first relaxes the start for a time ``T``.
``--method green-kubo`` (periodic, thermal scenes) takes the moduli from the equilibrium stress
autocorrelation instead, ``--method both`` does both.  At zero temperature the drag gives G''.
The drive runs ``implicit`` (theta = 1 with a bath, 1/2 without) unless the scene or
``--integrator``/``--theta`` say otherwise; a frequency whose run fails is retried with theta = 1
and a finer step, with a warning.  Each frequency is written as it finishes; after an interrupt,
``--resume`` runs the rest into the same DIR.
See :mod:`femld.networks.rheology` for the estimators and their errors.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from .. import registry
from ..errors import SceneError
from ..scene import Scene
from .common import read_partial

__all__ = ["add_rheology_command", "cmd_rheology"]


def cmd_rheology(args) -> int:
    from ..networks.periodic import linear_spectrum
    from ..networks.rheology import green_kubo_moduli, oscillatory_moduli, parse_omegas

    path = Path(args.scene)
    if not path.is_file():
        raise SceneError(f"scene file {args.scene!r} does not exist; give a scene YAML file")
    scene = Scene.from_yaml(path)
    omegas = parse_omegas(args.omega)
    if not (args.burn_in >= 0 and args.burn_in < float("inf")):
        raise SceneError(f"--burn-in {args.burn_in}: give a time >= 0")
    for name, v, lo in (
        ("--cycles", args.cycles, 1),
        ("--transient", args.transient, 0),
        ("--steps-per-cycle", args.steps_per_cycle, 8),
    ):
        if v < lo:
            raise SceneError(f"{name} {v}: give an integer >= {lo}")
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    model = scene.compile()
    if args.method in ("green-kubo", "both"):
        if model.periodic is None or model.bath is None:
            raise SceneError(
                "--method green-kubo needs a periodic (model.periodic) thermal (model.bath) "
                "scene; use --method oscillatory for this one"
            )
    if args.theta is not None and not (0.5 <= args.theta <= 1.0):
        raise SceneError(f"--theta {args.theta}: give 0.5 <= theta <= 1 (1/2: second order)")
    fingerprint = _fingerprint(scene, omegas, args)
    done = _partial_table(Path(args.out), fingerprint) if args.resume else None
    table = None
    kept: list[int] = []
    title = f"{path.name}: G', G''"

    def keep(partial) -> None:
        """Write the frequencies finished so far (info complete: false)."""
        partial.info["scene"] = str(path)
        partial.info["fingerprint"] = fingerprint
        partial.write(args.out, title=title + " (partial)")
        kept.append(len(partial.rows()))

    if args.method in ("oscillatory", "both"):
        try:
            table = oscillatory_moduli(
                scene,
                omegas,
                args.amplitude,
                cycles=args.cycles,
                transient=args.transient,
                steps_per_cycle=args.steps_per_cycle,
                progress=progress,
                subtraction=args.subtraction,
                burn_in=args.burn_in,
                integrator=args.integrator,
                theta=args.theta,
                retry=not args.no_retry,
                done=done,
                on_point=keep,
            )
        except KeyboardInterrupt:
            n = kept[-1] if kept else 0
            print(
                f"femld: interrupted after {n} of {len(omegas)} frequencies; they are kept in "
                f'{Path(args.out) / "moduli.json"} ("complete": false); the same command with '
                "--resume runs the others",
                file=sys.stderr,
            )
            raise
    if args.method in ("green-kubo", "both"):
        gk = green_kubo_moduli(
            scene,
            omegas,
            every=args.every,
            progress=progress,
            integrator=args.integrator,
            theta=args.theta,
        )
        table = gk if table is None else table.extend(gk)
    if model.periodic is not None and model.bath is None:
        import numpy as np

        w = np.geomspace(omegas.min(), omegas.max(), 60)
        ex = linear_spectrum(model, w)
        table.info["exact_zero_temperature"] = {
            "omega": w.tolist(),
            "G_storage": ex.real.tolist(),
            "G_loss": ex.imag.tolist(),
        }
    table.info["scene"] = str(path)
    table.info["fingerprint"] = fingerprint
    table.info["complete"] = True
    paths = table.write(args.out, title=title)
    for w in table.info.get("warnings", []):
        print(f"femld: warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(f"{'omega':>12} {'G_storage':>13} {'G_loss':>13} {'sem':>10} {'sem':>10}  method")
        for r in table.rows():
            print(
                f"{r['omega']:12.5g} {r['G_storage']:13.6g} {r['G_loss']:13.6g} "
                f"{r['G_storage_sem']:10.3g} {r['G_loss_sem']:10.3g}  {r['method']}"
            )
        print(f"moduli: {paths['csv']}, {paths['json']}, figure {paths['png']}")
    return 0


#: the options that change the numbers of a frequency: a resumed run must repeat them
_RESULT_OPTIONS = (
    "amplitude", "method", "cycles", "transient", "steps_per_cycle", "every", "subtraction",
    "burn_in", "integrator", "theta", "no_retry",
)  # fmt: skip


def _fingerprint(scene: Scene, omegas, args) -> str:
    """A hash of the scene, the frequencies and the options that change the numbers."""
    opts = {k: getattr(args, k) for k in _RESULT_OPTIONS}
    text = json.dumps([scene.to_json(), [float(w) for w in omegas], opts], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _partial_table(out: Path, fingerprint: str):
    """The interrupted run's moduli table in ``out`` to resume (:func:`.common.read_partial`)."""
    from ..networks.rheology import ModuliTable

    return read_partial(
        out / "moduli.json", ModuliTable.from_json, lambda t: t.info, fingerprint, "rheology run"
    )


def add_rheology_command(sub) -> None:
    p = sub.add_parser(
        "rheology",
        help="viscoelastic moduli G'(omega), G''(omega) by oscillatory shear or Green-Kubo",
        description=__doc__.split("\n\n")[1],
    )
    p.add_argument("scene", help="scene YAML (model.periodic or model.shear, material.EA)")
    p.add_argument(
        "--omega",
        default="1e2:1e6:9",
        help="angular frequencies: lo:hi:n (log-spaced) or a comma list",
    )
    p.add_argument("--amplitude", type=float, default=1e-3, help="strain amplitude gamma_0")
    p.add_argument("--out", required=True, help="output directory (moduli.csv/json/png)")
    p.add_argument(
        "--method",
        choices=("oscillatory", "green-kubo", "both"),
        default="oscillatory",
        help="oscillatory shear, Green-Kubo from equilibrium fluctuations, or both",
    )
    p.add_argument("--cycles", type=int, default=4, help="measured cycles per frequency")
    p.add_argument("--transient", type=int, default=2, help="cycles discarded first")
    p.add_argument("--steps-per-cycle", type=int, default=200, help="time steps per period")
    p.add_argument(
        "--every", type=int, default=1, help="Green-Kubo: sample the stress every N steps"
    )
    p.add_argument(
        "--subtraction",
        action="store_true",
        help="oscillatory: run each member at +amplitude and -amplitude with the same noise and "
        "project the half difference (same mean, error bars 10-20x smaller, twice the cost)",
    )
    p.add_argument(
        "--burn-in",
        type=float,
        default=0.0,
        help="oscillatory: time of implicit theta = 1 dynamics (200 steps) before the drive",
    )
    p.add_argument(
        "--integrator",
        choices=sorted(registry.integrators.names()),
        default=None,
        help="integrator of the runs (default: the scene's where it can follow a driven strain, "
        "else implicit); oscillatory shear needs one that can (implicit)",
    )
    p.add_argument(
        "--theta",
        type=float,
        default=None,
        help="implicit theta, 1/2 (second order) to 1 (L-stable) (default: 1 with a bath, "
        "1/2 without, or the scene's)",
    )
    p.add_argument(
        "--no-retry",
        action="store_true",
        help="oscillatory: stop at a frequency whose run fails instead of retrying it with "
        "per-member tangents, theta = 1 and a finer step",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out: its finished frequencies are kept as "
        "written (same scene and options needed)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but warnings")
    p.set_defaults(fn=cmd_rheology, command="rheology")
