"""Fig. 9 of the FEM-LD paper: non-affinity Afn (Eq. 19) of the network vs shear strain.

Afn is evaluated on the athermal equilibrium and on the time- and ensemble-averaged
displacement of the thermal runs.  With ``--table`` it reads the JSON table that
``network_fig7_stress_strain.py`` writes (``<out>.ATP-120nm.json``) instead of running the
sweep again.

Usage::

    python examples/network_fig9_nonaffinity.py [--quick | --smoke] [--table T.json]
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from network_common import mode_parser, paper_network, paper_scene, save_figure, settings

from femld.networks.shear import strain_sweep


def main(argv=None):
    ap = mode_parser(__doc__, "figures/network_fig9.png")
    ap.add_argument("--table", default=None, help="shear table JSON from the Fig. 7 example")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if args.table:
        rows = json.loads(Path(args.table).read_text())["rows"]
    else:
        cfg = settings(args)
        scene = paper_scene(paper_network(), steps=cfg["steps"], ensemble=cfg["ensemble"])
        rows = strain_sweep(scene, cfg["strains"]).rows()
    g = np.array([r["gamma"] for r in rows])
    afn_th = np.array([r["afn"] for r in rows])
    afn_se = np.array([r.get("afn_sem", np.nan) for r in rows])  # older tables have none
    afn_ath = np.array([r["afn_athermal"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.loglog(g, afn_ath, "C0-s", ms=4, label="without thermal noise (static equilibrium)")
    has = np.isfinite(afn_se)
    ax.errorbar(
        g, afn_th, yerr=np.where(has, afn_se, 0.0), fmt="C3-o", ms=4, capsize=3,
        label="with thermal noise (mean displacement; 1 SE, jackknife over the runs)"
        if has.any() else "with thermal noise (mean displacement; no SE in this table)",
    )  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("shear strain gamma (dimensionless)")
    ax.set_ylabel("Afn (Eq. 19, dimensionless)")
    runs = "" if args.table else f", {cfg['ensemble']} runs of t* = 8 in {cfg['steps']} steps"
    ax.set_title(f"non-affinity of the network of Fig. 5{runs}", fontsize=9)
    ax.legend(fontsize=8)
    out = save_figure(fig, args.out)
    for r in rows:
        print(
            f"gamma = {r['gamma']:.4g}: Afn thermal {r['afn']:.4g} +/- "
            f"{r.get('afn_sem', float('nan')):.2g}, athermal {r['afn_athermal']:.4g}"
        )
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
