"""Figs. A4/A5 of the FEM-LD paper: finite axial drag leaves the equilibrium unchanged.

The hinged extensible filament of Fig. 4 at zero nominal strain is run with finite axial drag
xi_ax / xi = 0.2, 0.5, 1 (``finite-axial-drag``, Appendix A: explicit step of u and w with an
axial random load) and in the fast-axial limit xi_ax -> 0 (the paper's scheme).  Panel (a):
ensemble mean <w(L/2)^2> vs time; panel (b): <F> vs time (negative: tensile at zero strain).
Equilibrium averages must agree within their standard errors, with the exact theory of <F>
and with the exact sampler (``metropolis``, a long run) on both; each run's average over
t >= burn-in is drawn with its standard error beside its trace.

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


def exact_reference(n, B, t_end, seed=101):
    """The model's exact equilibrium <w(L/2)^2>, <F> at eps = 0: the ``metropolis`` sampler
    (exact at any dt) at dt = 0.1 tau_1 over ``t_end``, its standard error from the members."""
    d = buckling_scene(0.0, 2, n, "consistent", 0.1 * TAU1, t_end, 5 * TAU1, B, seed=seed)
    d["integrator"] = {"type": "metropolis", "dt": 0.1 * TAU1}
    d["run"]["sample_every"] = 1
    o = femld.run_scene(femld.Scene.model_validate(d)).summary["observables"]
    return o["midpoint_w2"], o["axial_force"]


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
    W2 = 48 * EI / (KT * L**3)  # <w^2> in units of the tensionless kT L^3 / (48 EI)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    t0 = time.perf_counter()
    ref_w2, ref_F = exact_reference(n, 16 if args.smoke else 64, (20 if args.smoke else 200) * TAU1)
    print(
        f"exact sampler reference: <w^2>/(kTL^3/48EI) = {ref_w2['mean'] * W2:.4f} +/- "
        f"{ref_w2['sem'] * W2:.4f}, <F>/F_c0 = {ref_F['mean'] / F_C:+.4f} +/- "
        f"{ref_F['sem'] / F_C:.4f} (theory {F_th:+.4f})"
    )
    x_end = t_end / TAU1
    for k, ratio in enumerate([0.0, 0.2, 0.5, 1.0]):
        d = buckling_scene(
            0.0, 2, n, "consistent", 1.0, t_end, burn_in, B, seed=7 + k, xi_axial=ratio
        )
        d["integrator"]["dt"] = explicit_dt(d)
        res = femld.run_scene(femld.Scene.model_validate(d))
        o = res.summary["observables"]
        lab = "fast axial (xi_ax -> 0)" if ratio == 0 else f"xi_ax/xi = {ratio}"
        tt = res.times / TAU1
        w2, F = o["midpoint_w2"], o["axial_force"]
        # the run's average over t >= burn-in with 1 SE, as a marker right of its trace
        xm = x_end * (1.04 + 0.025 * k)
        for ax, key, unit, est in ((ax1, "midpoint_w2", W2, w2), (ax2, "axial_force", 1 / F_C, F)):
            (line,) = ax.plot(tt, res.averaged(key) * unit, lw=0.6, alpha=0.8)
            ax.errorbar(
                xm, est["mean"] * unit, yerr=est["sem"] * unit, fmt="o", ms=4, capsize=3,
                color=line.get_color(),
                label=f"{lab}: {est['mean'] * unit:.3f} +/- {est['sem'] * unit:.3f}",
            )  # fmt: skip
        print(
            f"{lab:24s}: <w^2>/(kTL^3/48EI) = {w2['mean'] * W2:.4f} +/- "
            f"{w2['sem'] * W2:.4f}, <F>/F_c0 = {F['mean'] / F_C:+.4f} +/- "
            f"{F['sem'] / F_C:.4f} (theory {F_th:+.4f}); dt = {d['integrator']['dt']:.3g}, "
            f"{res.summary['steps']} steps, {res.summary['wall_s']:.1f} s"
        )
    for ax, est, unit in ((ax1, ref_w2, W2), (ax2, ref_F, 1 / F_C)):
        m, e = est["mean"] * unit, est["sem"] * unit
        ax.axhspan(m - e, m + e, color="0.6", alpha=0.35, lw=0)
        ax.axhline(m, color="0.3", lw=0.8, label=f"exact sampler (metropolis): {m:.3f} +/- {e:.3f}")
        ax.axvspan(0, burn_in / TAU1, color="0.9", zorder=0)
    ax2.axhline(F_th, color="k", ls=":", label=f"exact theory (4 elements): {F_th:.3f}")
    ax1.set_xlabel(r"$t/\tau_1$ (shaded: burn-in, not averaged; dots: averages $\pm$ 1 SE)")
    ax2.set_xlabel(r"$t/\tau_1$ (shaded: burn-in, not averaged; dots: averages $\pm$ 1 SE)")
    ax1.set_ylabel(r"$\langle w(L/2)^2\rangle / (k_BTL^3/48EI)$")
    ax2.set_ylabel(r"$\langle F\rangle / F_{c0}$")
    ax1.set_title(rf"(a) midpoint fluctuation, $\varepsilon = 0$, ensemble means of {B} runs")
    ax2.set_title(rf"(b) axial force, $\varepsilon = 0$, ensemble means of {B} runs")
    for ax in (ax1, ax2):
        ax.set_xlim(0, x_end * 1.15)
        ax.legend(fontsize=6.5, loc="lower right" if ax is ax1 else "upper right")
    ax1.set_ylim(bottom=0)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    print(f"figure written to {out} ({time.perf_counter() - t0:.1f} s)")
    return out


if __name__ == "__main__":
    main()
