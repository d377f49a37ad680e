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


def add_network_commands(sub) -> None:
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
