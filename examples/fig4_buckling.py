"""Fig. 4 of the FEM-LD paper: thermal buckling of a hinged extensible filament, 2D and 3D.

A hinged-hinged filament with EI/(kT L) = 100 and EA L/kT = 1e6 is held at a fixed end
shortening Delta = eps L; the time- and ensemble-averaged axial force <F> (positive in
compression) is plotted against eps / eps_c0 together with the exact mode-sum theory
(:mod:`femld.theory.buckling`): the continuum (lines) and the discrete model of the same mesh
(thin lines).

The default sampler is ``metropolis`` at ``dt = 0.1 tau_1``, about 10^4 times the explicit
stability limit: its averages are the exact equilibrium of the discrete model, so the points
fall on the thin lines within their error bars (1 SE of the ensemble mean).  ``--integrator
euler-maruyama`` runs the paper's fast-axial explicit scheme (Eqs. 13-18) at 0.4 of its
stability limit instead.

Usage::

    python examples/fig4_buckling.py [--quick | --smoke] [--noise consistent|element]
        [--integrator metropolis|euler-maruyama]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import femld
from femld.theory.buckling import continuum_axial_force, discrete_axial_force, hinged_beam_matrices

EI, EA, L, KT, XI = 100.0, 1e6, 1.0, 1.0, 1.0
EPS_C = np.pi**2 * EI / (EA * L**2)
F_C = np.pi**2 * EI / L**2
TAU1 = XI * L**4 / (np.pi**4 * EI)


def buckling_scene(ratio, dim, n, noise, dt, t_end, burn_in, ensemble, seed, xi_axial=0.0):
    """Scene dict: hinged filament with the end shortened by ``ratio * eps_c0 * L``."""
    zero = [0.0] * dim
    end = [L] + [0.0] * (dim - 1)
    disp = [-ratio * EPS_C * L] + [0.0] * (dim - 1)
    return {
        "model": {
            "dimension": dim,
            "element": "beam2d" if dim == 2 else "beam3d",
            "bath": {"kT": KT, "xi": XI, "xi_axial": xi_axial, "noise": noise},
            "filaments": [
                {
                    "id": "f1",
                    "points": [zero, end],
                    "n_elements": n,
                    "material": {"EI": EI, "EA": EA},
                }
            ],
            "supports": [
                {"type": "hinge", "filament": "f1", "at": "start"},
                {"type": "prescribed", "filament": "f1", "at": "end", "displacement": disp},
            ],
        },
        "integrator": {
            "type": "euler-maruyama" if xi_axial == 0 else "finite-axial-drag",
            "dt": dt,
        },
        "run": {
            "t_end": t_end,
            "burn_in": burn_in,
            "sample_every": 20,
            "ensemble": ensemble,
            "seed": seed,
        },
        "observe": ["axial_force", "midpoint_w2"],
    }


def explicit_dt(d, frac=0.4):
    """``frac`` of the explicit stability limit of a scene dict."""
    from femld.timestep import time_scales

    return frac * time_scales(femld.Scene.model_validate(d).compile()).explicit_limit


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few points, short runs (~1.5 min)")
    ap.add_argument("--smoke", action="store_true", help="seconds-long runs (tests only)")
    ap.add_argument("--noise", default="consistent", choices=["consistent", "element"])
    ap.add_argument("--integrator", default="metropolis", choices=["metropolis", "euler-maruyama"])
    ap.add_argument("--out", default="figures/fig4_buckling.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if args.smoke:
        n, ratios, t_end, B = 4, [0.0, 3.0], 4 * TAU1, 4
    elif args.quick:
        n, ratios, t_end, B = 4, [0.0, 1.0, 2.0, 3.0, 5.0, 10.0], 12 * TAU1, 16
    else:
        ratios = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0]
        n, t_end, B = 4, (40 if args.integrator == "metropolis" else 20) * TAU1, 64
    # the equilibrium start leaves only the anharmonic part to relax
    burn_in = min(2 * TAU1, 0.5 * t_end)
    t0 = time.perf_counter()
    table = []
    Kb, G = hinged_beam_matrices(n, L, EI)
    for dim in (2, 3):
        for k, r in enumerate(ratios):
            d = buckling_scene(r, dim, n, args.noise, 1.0, t_end, burn_in, B, seed=100 * dim + k)
            if args.integrator == "metropolis":
                d["integrator"] = {"type": "metropolis", "dt": 0.1 * TAU1}
                d["run"]["sample_every"] = 2
            else:
                d["integrator"]["dt"] = explicit_dt(d)
            res = femld.run_scene(femld.Scene.model_validate(d))
            o = res.summary["observables"]["axial_force"]
            th = discrete_axial_force(r * EPS_C, Kb, G, EA, L, KT, dim=dim)
            row = {
                "dim": dim,
                "eps_ratio": r,
                "F_ratio": o["mean"] / F_C,
                "sem": o["sem"] / F_C,
                "discrete_theory": th / F_C,
                "continuum_theory": continuum_axial_force(r * EPS_C, EI, EA, L, KT, dim=dim) / F_C,
                "steps": res.summary["steps"],
                "dt_over_tau1": res.summary["dt"] / TAU1,
                "integrator": res.summary["integrator"],
                "acceptance": res.summary.get("acceptance"),
                "wall_s": res.summary["wall_s"],
            }
            table.append(row)
            print(
                f"{dim}D eps/eps_c0 = {r:5.2f}: F/F_c0 = {row['F_ratio']:+.4f} +/- "
                f"{row['sem']:.4f}  discrete theory {row['discrete_theory']:+.4f}  "
                f"continuum {row['continuum_theory']:+.4f}  "
                f"({(row['F_ratio'] - row['discrete_theory']) / row['sem']:+.2f} SE)"
            )
    fig, ax = plt.subplots(figsize=(6.2, 4.4))
    grid = np.linspace(0, max(ratios), 200)
    for dim, ls, mk in ((2, "-", "o"), (3, "--", "s")):
        ax.plot(
            grid,
            continuum_axial_force(grid * EPS_C, EI, EA, L, KT, dim=dim) / F_C,
            "k" + ls,
            lw=1.2,
            label=f"{dim}D theory (continuum)",
        )
        ax.plot(
            grid,
            discrete_axial_force(grid * EPS_C, Kb, G, EA, L, KT, dim=dim) / F_C,
            color="0.6",
            ls=ls,
            lw=0.8,
            label=f"{dim}D theory ({n} elements)",
        )
        rows = [t for t in table if t["dim"] == dim]
        ax.errorbar(
            [t["eps_ratio"] for t in rows],
            [t["F_ratio"] for t in rows],
            yerr=[t["sem"] for t in rows],
            fmt=mk,
            mfc="none",
            capsize=3,
            color="C0" if dim == 2 else "C3",
            label=f"FEM-LD {dim}D ({B} runs, 1 SE)",
        )
    ax.set_xlabel(r"$\varepsilon/\varepsilon_{c0}$")
    ax.set_ylabel(r"$\langle F\rangle / F_{c0}$")
    how = (
        r"metropolis, $\Delta t = 0.1\,\tau_1$ (exact)"
        if args.integrator == "metropolis"
        else r"Euler-Maruyama, $\Delta t = 0.4\,\Delta t_{\max}$"
    )
    ax.set_title(r"thermal buckling, $EI/k_BTL=100$, $EAL/k_BT=10^6$" + "\n" + how, fontsize=10)
    ax.axhline(0, color="0.8", lw=0.5)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    out.with_suffix(".json").write_text(json.dumps(table, indent=1))
    print(f"figure written to {out} ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
