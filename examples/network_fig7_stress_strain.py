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

from femld.networks.shear import ShearTable, regime_transitions, strain_sweep

PANELS = (
    ("ATP-120nm", r"(a) $L$ = 120 nm: $EI/(k_BT L)$ = 100, $EA L/k_BT$ = $10^6$"),
    ("ATP-1.2um", r"(b) $L$ = 1.2 µm: $EI/(k_BT L)$ = 10, $EA L/k_BT$ = $10^7$"),
)


#: the 1.2 um material (EI ten times smaller, EA ten times larger) is sampled at the paper's
#: dt too: the projected proposal (``metropolis`` ``proposal: auto``) keeps its stiff
#: stretching shells and accepts about 0.7 of the moves where the linearised one accepted none;
#: its thermal stress is noisier (the tension noise of EA L/kT = 1e7), so it runs more members
ENSEMBLE = {"ATP-1.2um": 4}


def sweep(material: str, cfg: dict, seed: int = 0, ensemble: int | None = None, on_level=None):
    """The strain sweep of one panel; ``on_level(table)`` sees the table after every level."""
    net = paper_network(material=material)
    tstar, steps, strains = 8.0, cfg["steps"], cfg["strains"]
    B = ensemble or cfg["ensemble"] * ENSEMBLE.get(material, 1)
    scene = paper_scene(net, tstar=tstar, steps=steps, ensemble=B, seed=seed)
    table = strain_sweep(scene, strains, on_level=on_level)
    table.meta["tstar"] = tstar
    table.meta["ensemble"] = B
    return table


def plot_panel(ax, table, title):
    g = table.column("gamma")
    tau, sem = table.best()
    tau, sem = tau / table.G0, sem / table.G0
    raw = table.column("tau_over_G0")
    ath = table.column("tau_athermal_over_G0")
    tstar = table.meta.get("tstar", 8.0)
    acc = np.nanmean(table.column("acceptance"))
    raw_sem = table.column("tau_sem") / table.G0
    ax.loglog(g, g, "k:", lw=1, label=r"linear response $\tau = G_0\gamma$")
    ax.loglog(g, ath, "C0-", lw=1.5, label="without thermal noise")

    def bars(y, e):
        """1 SE bars on a log axis: a lower bar that would reach 0 stops at y / 20 (drawn
        with a caret there), so no bar leaves the axis."""
        low = np.minimum(e, 0.95 * y)
        return np.vstack([low, e]), e >= 0.95 * y

    rpos = raw > 0
    e_raw, _ = bars(raw[rpos], raw_sem[rpos])
    ax.errorbar(
        g[rpos] * 1.04, raw[rpos], yerr=e_raw, fmt=".", color="0.6", ms=4, capsize=1.5, lw=0.8,
        label="with noise, plain average, 1 SE",
    )  # fmt: skip
    pos = tau > 0
    e_zv, open_low = bars(tau[pos], sem[pos])
    ax.errorbar(
        g[pos],
        tau[pos],
        yerr=e_zv,
        fmt="o",
        color="C3",
        ms=4,
        capsize=2,
        label=(
            f"with noise, zero-variance estimate, 1 SE (metropolis, "
            f"{table.meta.get('ensemble', 4)} runs, t* = {tstar:g}, "
            f"acceptance {acc:.2f})"
        ),
    )
    if np.any(open_low):
        gl, yl = g[pos][open_low], 0.05 * tau[pos][open_low]
        ax.plot(gl, yl, "v", color="C3", ms=4, label="lower 1 SE bar reaches 0 (cut)")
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
    for key, lab, y in (("I_II", "I | II", 0.97), ("II_III", "II | III", 0.84)):
        if np.isfinite(tr[key]):
            gk = np.interp(tr[key], ath, g)
            ax.axvline(gk, color="0.5", ls="--", lw=0.8)
            ax.annotate(
                f"{lab} at $\\gamma$ = {gk:.2g}\n($\\tau/G_0$ = {tr[key]:.3g})",
                (gk, y),
                xycoords=("data", "axes fraction"),
                xytext=(3, 0),
                textcoords="offset points",
                fontsize=7,
                va="top",
                ha="left",
                bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1},
            )
    ax.set_xlabel(r"shear strain $\gamma$ (dimensionless)")
    ax.set_ylabel(r"shear stress $\tau / G_0$ (dimensionless)")
    if acc < 0.2:  # a chain that hardly moves shows its start, and says so
        title += f"\nNOT MIXED: acceptance {acc:.2f}, the thermal points are near their start"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6.5, loc="lower right")
    return tr


def main(argv=None):
    ap = mode_parser(__doc__, "figures/network_fig7.png")
    ap.add_argument("--replot", action="store_true", help="re-plot the tables of <out>.*.json")
    ap.add_argument(
        "--materials",
        default=",".join(m for m, _ in PANELS),
        help="panels to run (the others are re-plotted from <out>.*.json)",
    )
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = settings(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, (material, title) in zip(axes, PANELS, strict=True):
        t0 = time.perf_counter()
        dest = out.with_suffix(f".{material}.json")
        if args.replot or material not in args.materials.split(","):  # tables written before
            table = ShearTable.from_json(dest.read_text())
            plot_panel(ax, table, title)
            print(f"{material}: re-plotted from {dest}")
            continue
        partial = out.with_suffix(f".{material}.partial.json")
        # the levels finished so far, kept should the run be stopped (a panel takes hours)
        table = sweep(material, cfg, on_level=lambda t, path=partial: path.write_text(t.to_json()))
        partial.unlink(missing_ok=True)
        wall = time.perf_counter() - t0
        tr = plot_panel(ax, table, title)
        print(
            f"{material}: G0 = {table.G0:.6g}, {len(table)} levels in {wall:.1f} s "
            f"(thermal {table.meta['thermal_wall_s']:.1f} s)"
        )
        print(table.format())
        print(f"{material}: transitions tau/G0: I->II {tr['I_II']:.3g}, II->III {tr['II_III']:.3g}")
        data = json.loads(table.to_json())
        data["transitions"] = tr
        data["wall_s"] = wall
        dest.write_text(json.dumps(data, indent=2))
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
