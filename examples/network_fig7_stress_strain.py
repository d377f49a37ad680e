"""Fig. 7 of the FEM-LD paper: shear stress vs strain of the actin network, with and without
thermal noise, for mesh sizes L = 120 nm (a) and L = 1.2 um (b); regimes I-III marked.

Each strain level starts from the affinely sheared network and runs ``t* = 8`` with 4 ensemble
members (the paper's four independent calculations); the athermal curve is the static
equilibrium (Newton, continuation in gamma); ``G0`` is the zero-temperature linear modulus.
Transitions (``femld.networks.shear.regime_transitions``): I -> II where the thermal stress
comes within 10 % of the athermal one, II -> III where the athermal stress exceeds the linear
response ``G0 gamma`` by 10 %.  Tables go to ``<out>.<material>.json`` (Fig. 9 reuses them).

Usage::

    python examples/network_fig7_stress_strain.py [--quick | --smoke]
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from network_common import mode_parser, paper_network, paper_scene, settings

from femld.networks.shear import regime_transitions, strain_sweep

PANELS = (
    ("ATP-120nm", "(a) L = 120 nm: EI/(kT L) = 100, EA L/kT = 1e6"),
    ("ATP-1.2um", "(b) L = 1.2 um: EI/(kT L) = 10, EA L/kT = 1e7"),
)


def sweep(material: str, cfg: dict, seed: int = 0):
    net = paper_network(material=material)
    scene = paper_scene(net, steps=cfg["steps"], ensemble=cfg["ensemble"], seed=seed)
    return strain_sweep(scene, cfg["strains"])


def plot_panel(ax, table, title):
    g = table.column("gamma")
    tau, sem = table.column("tau_over_G0"), table.column("tau_sem") / table.G0
    ath = table.column("tau_athermal_over_G0")
    ax.loglog(g, g, "k:", lw=1, label="linear response tau = G0 gamma")
    ax.loglog(g, ath, "C0-", lw=1.5, label="without thermal noise")
    pos = tau > 0
    ax.errorbar(
        g[pos],
        tau[pos],
        yerr=sem[pos],
        fmt="o",
        color="C3",
        ms=4,
        capsize=2,
        label="with thermal noise (4 runs, t* = 8)",
    )
    if np.any(~pos):
        ax.plot(
            g[~pos],
            -tau[~pos],
            "o",
            mfc="none",
            color="C3",
            ms=5,
            label="with noise, tau < 0 (|tau| shown)",
        )
    tr = regime_transitions(table)
    for key, lab in (("I_II", "I | II"), ("II_III", "II | III")):
        if np.isfinite(tr[key]):
            gk = np.interp(tr[key], ath, g)
            ax.axvline(gk, color="0.5", ls="--", lw=0.8)
            ax.text(
                gk,
                ax.get_ylim()[1] if False else 0.3,
                f" {lab}\n tau/G0 = {tr[key]:.3g}",
                fontsize=7,
                va="top",
            )
    ax.set_xlabel("shear strain gamma")
    ax.set_ylabel("tau / G0")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return tr


def main(argv=None):
    args = mode_parser(__doc__, "figures/network_fig7.png").parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = settings(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, (material, title) in zip(axes, PANELS, strict=True):
        t0 = time.perf_counter()
        table = sweep(material, cfg)
        wall = time.perf_counter() - t0
        tr = plot_panel(ax, table, title)
        print(
            f"{material}: G0 = {table.G0:.6g}, {len(table)} levels in {wall:.1f} s "
            f"(thermal {table.meta['thermal_wall_s']:.1f} s)"
        )
        print(table.format())
        print(f"{material}: transitions tau/G0: I->II {tr['I_II']:.3g}, II->III {tr['II_III']:.3g}")
        dest = out.with_suffix(f".{material}.json")
        data = json.loads(table.to_json())
        data["transitions"] = tr
        data["wall_s"] = wall
        dest.write_text(json.dumps(data, indent=2))
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
