"""Figs. A4/A5 of the FEM-LD paper: finite axial drag leaves the equilibrium unchanged.

The hinged extensible filament of Fig. 4 at zero nominal strain is run with finite axial drag
xi_ax / xi = 0.2, 0.5, 1 (``finite-axial-drag``, Appendix A: explicit step of u and w with an
axial random load) and in the fast-axial limit xi_ax -> 0 (the paper's scheme).  Panel (a):
ensemble mean <w(L/2)^2> vs time; panel (b): <F> vs time (negative: tensile at zero strain).
Equilibrium averages must agree within their standard errors and with the exact theory.

Usage::

    python examples/figA5_axial_drag.py [--quick | --smoke]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from fig4_buckling import EA, EI, F_C, KT, TAU1, L, buckling_scene, explicit_dt

import femld
from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", default="figures/figA5_axial_drag.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 4
    t_end, B = (
        (1.5 * TAU1, 4) if args.smoke else ((5 * TAU1, 12) if args.quick else (12 * TAU1, 32))
    )
    burn_in = min(2 * TAU1, 0.5 * t_end)
    Kb, G = hinged_beam_matrices(n, L, EI)
    F_th = discrete_axial_force(0.0, Kb, G, EA, L, KT, dim=2) / F_C
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    t0 = time.perf_counter()
    for k, ratio in enumerate([0.0, 0.2, 0.5, 1.0]):
        d = buckling_scene(
            0.0, 2, n, "consistent", 1.0, t_end, burn_in, B, seed=7 + k, xi_axial=ratio
        )
        d["integrator"]["dt"] = explicit_dt(d)
        res = femld.run_scene(femld.Scene.model_validate(d))
        o = res.summary["observables"]
        lab = "fast axial (xi_ax -> 0)" if ratio == 0 else f"xi_ax/xi = {ratio}"
        tt = res.times / TAU1
        ax1.plot(tt, res.averaged("midpoint_w2") * 48 * EI / (KT * L**3), lw=0.8, label=lab)
        ax2.plot(tt, res.averaged("axial_force") / F_C, lw=0.8, label=lab)
        w2, F = o["midpoint_w2"], o["axial_force"]
        print(
            f"{lab:24s}: <w^2>/(kTL^3/48EI) = {w2['mean'] * 48 * EI:.4f} +/- "
            f"{w2['sem'] * 48 * EI:.4f}, <F>/F_c0 = {F['mean'] / F_C:+.4f} +/- "
            f"{F['sem'] / F_C:.4f} (theory {F_th:+.4f}); dt = {d['integrator']['dt']:.3g}, "
            f"{res.summary['steps']} steps, {res.summary['wall_s']:.1f} s"
        )
    ax2.axhline(F_th, color="k", ls=":", label="exact theory (4 elements)")
    ax1.set_xlabel(r"$t/\tau_1$")
    ax2.set_xlabel(r"$t/\tau_1$")
    ax1.set_ylabel(r"$\langle w(L/2)^2\rangle / (k_BTL^3/48EI)$")
    ax2.set_ylabel(r"$\langle F\rangle / F_{c0}$")
    ax1.set_title(r"(a) midpoint fluctuation, $\varepsilon = 0$")
    ax2.set_title(r"(b) axial force, $\varepsilon = 0$")
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    print(f"figure written to {out} ({time.perf_counter() - t0:.1f} s)")
    return out


if __name__ == "__main__":
    main()
