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
    afn_ath = np.array([r["afn_athermal"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.loglog(g, afn_ath, "C0-s", ms=4, label="without thermal noise (static equilibrium)")
    ax.loglog(g, afn_th, "C3-o", ms=4, label="with thermal noise (mean displacement)")
    ax.set_xlabel("shear strain gamma")
    ax.set_ylabel("Afn (Eq. 19)")
    ax.set_title("non-affinity of the network of Fig. 5", fontsize=9)
    ax.legend(fontsize=8)
    out = save_figure(fig, args.out)
    for r in rows:
        print(
            f"gamma = {r['gamma']:.4g}: Afn thermal {r['afn']:.4g}, athermal "
            f"{r['afn_athermal']:.4g}"
        )
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
