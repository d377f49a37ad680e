"""Commands ``femld shear`` (strain sweep of a network scene) and ``femld network`` (generate).

``femld shear SCENE --strains 1e-4:0.5:15 --out DIR`` writes ``DIR/shear.csv`` (columns
``gamma, tau, tau_sem, afn, tau_athermal, afn_athermal, tau_over_G0, tau_athermal_over_G0``)
and ``DIR/shear.json`` (the same rows plus ``G0``, ``H`` and the run settings).

``femld network mikado|lattice ... -o network.yaml`` writes a network scene that ``femld
shear``, ``femld run`` and ``femld solve`` accept.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..scene import Scene, SceneError

__all__ = ["add_network_commands", "parse_strains"]


def parse_strains(text: str) -> list[float]:
    """``a,b,c`` (a list) or ``lo:hi:n`` (``n`` log-spaced levels from ``lo`` to ``hi``)."""
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            lo_f, hi_f, n_i = float(lo), float(hi), int(n)
            if not (0 < lo_f < hi_f and n_i >= 2):
                raise ValueError
            return [float(g) for g in np.geomspace(lo_f, hi_f, n_i)]
        vals = [float(v) for v in text.split(",") if v.strip()]
        if not vals:
            raise ValueError
        return vals
    except ValueError:
        raise SceneError(
            f"--strains {text!r}: give a comma-separated list (1e-4,1e-3,0.01) or lo:hi:n "
            "with 0 < lo < hi and n >= 2 log-spaced levels (1e-4:0.5:15)"
        ) from None


def cmd_shear(args) -> int:
    from .shear import strain_sweep

    scene = Scene.from_yaml(Path(args.scene)) if Path(args.scene).exists() else None
    if scene is None:
        raise SceneError(f"scene file {args.scene!r} does not exist")
    strains = parse_strains(args.strains)
    thermal = not args.athermal_only
    table = strain_sweep(
        scene, strains, thermal=thermal, athermal=not args.no_athermal, progress=not args.quiet
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "shear.csv").write_text(table.to_csv())
    (out / "shear.json").write_text(table.to_json() + "\n")
    if not args.quiet:
        print(table.format())
        print(f"table: {out / 'shear.csv'}, {out / 'shear.json'}")
    return 0


def _material(args):
    from ..scene import Material

    return Material(EI=args.EI, EA=args.EA)


def _finish(args, spec):
    from ..scene import SimpleShear, ThermalBath

    update = {}
    if args.frame != "fixed":
        update["element_options"] = {**spec.element_options, "frame": args.frame}
    if args.kT is not None:
        update["bath"] = ThermalBath(kT=args.kT, xi=1.0, noise="consistent")
    if args.gamma is not None:
        base = spec.shear.model_dump() if spec.shear is not None else {}
        update["shear"] = SimpleShear(**{**base, "gamma": args.gamma})
    return spec.model_copy(update=update) if update else spec


def cmd_network(args) -> int:
    from .lattice import triangular_lattice
    from .mikado import mikado, network_stats
    from .paper import paper_network, paper_scene

    if args.kind == "paper":
        scene = paper_scene(paper_network(seed=args.seed, material=args.material))
        if args.gamma is not None:
            from .shear import sheared

            scene = scene.model_copy(update={"model": sheared(scene.model, args.gamma)})
        spec = scene.model
    else:
        from ..scene import SimpleShear

        shear = SimpleShear(gamma=0.0)
        if args.kind == "mikado":
            spec = mikado(
                args.filaments,
                length=args.length,
                box=tuple(args.box),
                seed=args.seed,
                polydispersity=args.polydispersity,
                element_size=args.element_size,
                material=_material(args),
                prune=not args.no_prune,
                shear=shear,
            )
        else:
            spec = triangular_lattice(
                spacing=args.spacing,
                rows=args.rows,
                cols=args.cols,
                element_size=args.element_size,
                material=_material(args),
                shear=shear,
            )
        spec = _finish(args, spec)
        scene = Scene(model=spec, observe=["shear_force", "shear_stress", "nonaffinity"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(scene.to_yaml())
    if not args.quiet:
        print(network_stats(spec))
        print(f"scene: {out}")
    return 0


def add_network_commands(sub) -> None:
    n = sub.add_parser(
        "network",
        help="generate a network scene: mikado (random), lattice (triangular) or paper (Fig. 5)",
    )
    n.add_argument("kind", choices=["mikado", "lattice", "paper"])
    n.add_argument("-o", "--out", required=True, help="scene YAML to write")
    n.add_argument("--seed", type=int, default=3, help="random seed (mikado, paper)")
    n.add_argument("--filaments", type=int, default=20, help="filament count (mikado)")
    n.add_argument("--length", type=float, default=2.5, help="filament length (mikado)")
    n.add_argument("--box", type=float, nargs=2, default=[3.0, 3.0], metavar=("W", "H"))
    n.add_argument("--polydispersity", type=float, default=0.0, help="relative std of lengths")
    n.add_argument("--no-prune", action="store_true", help="keep dangling ends and clusters")
    n.add_argument("--rows", type=int, default=4, help="lattice rows")
    n.add_argument("--cols", type=int, default=4, help="lattice columns")
    n.add_argument("--spacing", type=float, default=1.0, help="lattice spacing")
    n.add_argument("--element-size", type=float, default=None, help="largest element length")
    n.add_argument("--EI", type=float, default=100.0, help="bending rigidity (kT L)")
    n.add_argument("--EA", type=float, default=1e6, help="stretching rigidity (kT / L)")
    n.add_argument("--frame", choices=["fixed", "corotational"], default="corotational")
    n.add_argument("--kT", type=float, default=None, help="add a thermal bath (xi = 1)")
    n.add_argument("--gamma", type=float, default=None, help="shear strain of the scene")
    n.add_argument(
        "--material", default="ATP-120nm", help="paper: ATP-120nm, ATP-1.2um or ADP-120nm"
    )
    n.add_argument("--quiet", action="store_true")
    n.set_defaults(fn=cmd_network)

    s = sub.add_parser(
        "shear",
        help="strain sweep of a network scene under simple shear: gamma, tau, sem, Afn",
    )
    s.add_argument("scene")
    s.add_argument(
        "--strains", required=True, help="list a,b,c or log range lo:hi:n (e.g. 1e-4:0.5:15)"
    )
    s.add_argument("--out", required=True, help="output directory (shear.csv, shear.json)")
    s.add_argument("--athermal-only", action="store_true", help="zero temperature only")
    s.add_argument("--no-athermal", action="store_true", help="skip the zero-temperature column")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(fn=cmd_shear)
