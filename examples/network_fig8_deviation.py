"""Fig. 8 of the FEM-LD paper: deviation from linear response vs stress for several networks.

Six random networks drawn with the parameters of Fig. 5 (seeds 1-6; the first is drawn
again when a seed gives no load path) are sheared from gamma = 1e-4 to 0.5.  Plotted:
``tau / tau_0`` with ``tau_0 = G0 gamma`` against ``tau / G0``, athermal (lines) and thermal
(markers: the zero-variance estimate of the exact sampler, ``metropolis`` at the paper's dt,
t* = 8, 4 runs, 1 SE).  Curves of different networks collapse: the deviation is a function of
``tau / G0``.  Each network's table goes to ``<out>.seed<k>.json`` (``--replot`` re-draws the
figure from them).

Usage::

    python examples/network_fig8_deviation.py [--quick | --smoke | --replot]
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from network_common import mode_parser, paper_network, paper_scene, save_figure, settings

from femld.networks import network_stats
from femld.networks.shear import ShearTable, regime_transitions, strain_sweep


def networks(count: int):
    seeds, seed = [], 0
    while len(seeds) < count:
        seed += 1
        try:
            net = paper_network(seed=seed)
        except ValueError:  # no load path for this draw
            continue
        seeds.append((seed, net))
    return seeds


def main(argv=None):
    ap = mode_parser(__doc__, "figures/network_fig8.png")
    ap.add_argument("--replot", action="store_true", help="re-plot the tables of <out>.*.json")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = settings(args)
    count = 2 if args.smoke else (5 if args.quick else 6)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 5))
    t0 = time.perf_counter()
    for k, (seed, net) in enumerate(networks(count)):
        dest = out.with_suffix(f".seed{seed}.json")
        t1 = time.perf_counter()
        if args.replot:
            table = ShearTable.from_json(dest.read_text())
        else:
            scene = paper_scene(net, steps=cfg["steps"], ensemble=cfg["ensemble"], seed=100 * seed)
            table = strain_sweep(scene, cfg["strains"])
        g, G0 = table.column("gamma"), table.G0
        ath = table.column("tau_athermal")
        th, sem = table.best()  # the zero-variance estimate (plain average where it has none)
        c = f"C{k}"
        ax.semilogx(
            ath / G0,
            ath / (G0 * g),
            "-",
            color=c,
            lw=1.2,
            label=f"network {k + 1} (seed {seed}, G0 = {G0:.4g})",
        )
        pos = th > 0
        ax.errorbar(
            th[pos] / G0,
            th[pos] / (G0 * g[pos]),
            yerr=sem[pos] / (G0 * g[pos]),
            fmt="o",
            color=c,
            ms=3,
            alpha=0.7,
            capsize=1.5,
            lw=0.8,
        )
        tr = regime_transitions(table)
        st = network_stats(net)
        acc = np.nanmean(table.column("acceptance"))
        print(
            f"network {k + 1} (seed {seed}): {st.n_elements} elements, G0 = {G0:.6g}, "
            f"acceptance {acc:.2f}, transitions tau/G0: I->II {tr['I_II']:.3g}, "
            f"II->III {tr['II_III']:.3g} ({time.perf_counter() - t1:.1f} s)"
        )
        if not args.replot:
            data = json.loads(table.to_json())
            data["transitions"] = tr
            data["wall_s"] = time.perf_counter() - t1
            dest.write_text(json.dumps(data, indent=2))
    ax.axhline(1.0, color="k", ls=":", lw=1)
    ax.set_xlabel("tau / G0")
    ax.set_ylabel("tau / tau_0  (tau_0 = G0 gamma)")
    ax.set_yscale("log")
    run, integ = table.meta["run"], table.meta["integrator"]
    ax.set_title(
        "deviation from linear response (lines: athermal; markers: thermal)\n"
        f"{integ['type']} at dt = {integ['dt']:.3g}, zero-variance estimate, "
        f"1 SE over {run['ensemble']} runs of t* = {table.meta.get('tstar', 8.0):g}",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    path = save_figure(fig, str(out))
    print(f"{count} networks in {time.perf_counter() - t0:.1f} s")
    print(f"figure written to {path}")


if __name__ == "__main__":
    main()
