"""Fig. 3 of the FEM-LD paper: mean-square midpoint deflection of a hinged filament.

Panel (a): running time average of <w(L/2)^2> for three independent runs (each an ensemble of
independent filaments, different seeds) against the modal-analysis value kT L^3 / (48 EI) of
Eq. 5.  Panel (b): both noise models against the exact stationary value of the discrete model
(continuous-time Lyapunov equation) and the continuum value, for several meshes.

Usage::

    python examples/fig3_single_filament.py [--quick] [--out figures/fig3_single_filament.png]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import femld
from femld.theory.linear import em_stationary_covariance, midpoint_w2_exact, stationary_covariance

HERE = Path(__file__).resolve().parent
SCENE = HERE / "fig3_single_filament.yaml"


def variant(
    base: femld.Scene,
    n=None,
    noise=None,
    seed=None,
    ensemble=None,
    t_end=None,
    dt=None,
    burn_in=None,
    start=None,
):
    d = base.to_dict()
    if n is not None:
        d["model"]["filaments"][0]["n_elements"] = n
    if noise is not None:
        d["model"]["bath"]["noise"] = noise
    for key, val in (
        ("seed", seed),
        ("ensemble", ensemble),
        ("t_end", t_end),
        ("burn_in", burn_in),
        ("start", start),
    ):
        if val is not None:
            d["run"][key] = val
    if dt is not None:
        d["integrator"]["dt"] = dt
    d["observe"] = ["midpoint_w2"]
    return femld.Scene.model_validate(d)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (about a minute)")
    ap.add_argument("--smoke", action="store_true", help="seconds-long runs (tests only)")
    ap.add_argument("--out", default="figures/fig3_single_filament.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = femld.Scene.from_yaml(SCENE)
    EI = base.model.filaments[0].material.EI
    kT = base.model.bath.kT
    theory = kT / (48 * EI)
    tau1 = base.model.bath.xi / (np.pi**4 * EI)
    t0 = time.perf_counter()

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    # (a) three independent runs
    t_end = 5e-4 if args.quick else 1.5e-3
    ens = 24 if args.quick else 64
    if args.smoke:
        t_end, ens = 2e-5, 2
    for seed in (1, 2, 3):
        # the paper's Fig. 3a: relaxation from the straight filament (not the equilibrium draw)
        sc = variant(base, seed=seed, ensemble=ens, t_end=t_end, burn_in=0.0, start="reference")
        res = femld.run_scene(sc)
        t = res.times
        w2 = res.averaged("midpoint_w2")
        late = t >= 2 * tau1
        ax1.plot(t / tau1, w2 / theory, lw=0.9, label=f"run {seed} ({ens} filaments)")
        print(f"(a) run {seed}: mean over t > 2 tau_1 = {w2[late].mean() / theory:.3f} x theory")
    ax1.axhline(1.0, color="k", ls=":", label=r"Eq. 5: $k_BT L^3/48EI$")
    ax1.set_xlabel(r"time $t/\tau_1$,  $\tau_1=\xi L^4/\pi^4 EI$")
    ax1.set_ylabel(r"ensemble mean $\langle w(L/2)^2\rangle\,/\,(k_BT L^3/48EI)$")
    ax1.set_title("(a) FEM-LD, 10 elements, EI/(kT L) = 100")
    ax1.set_ylim(0, 2.0)
    ax1.legend(fontsize=8, loc="lower right")

    # (b) noise models vs exact discrete and continuum values
    ns = np.array([2, 4, 6, 8, 10, 16, 24, 40])
    exact_el = []
    for n in ns:
        m = variant(base, n=int(n), noise="element").compile()
        exact_el.append(midpoint_w2_exact(m, stationary_covariance(m)) / theory)
    ax2.semilogx(ns, exact_el, "C0-", label="exact discrete, element noise (Eq. 8)")
    ax2.axhline(1.0, color="C1", ls="-", label="exact discrete, consistent noise = continuum")
    runs = [(4, 1.5e-8, 2e-3, 256), (10, 4e-10, 6e-4, 40 if args.quick else 160)]
    if args.smoke:
        runs = [(4, 1.5e-8, 1e-3, 4), (10, 4e-10, 1e-4, 2)]
    lo, hi = min(exact_el), 1.0
    for k, (n, dt, te, B) in enumerate(runs):
        for j, noise in enumerate(("element", "consistent")):
            sc = variant(
                base,
                n=n,
                noise=noise,
                ensemble=B,
                t_end=te,
                dt=dt,
                seed=10 + k,
                burn_in=min(3 * tau1, 0.5 * te),
            )
            res = femld.run_scene(sc)
            o = res.summary["observables"]["midpoint_w2"]
            m = sc.compile()
            ex = midpoint_w2_exact(m, em_stationary_covariance(m, dt))
            x = n * (0.96 if j == 0 else 1.04)
            ax2.errorbar(
                x,
                o["mean"] / theory,
                yerr=o["sem"] / theory,
                fmt="o" if j == 0 else "s",
                color=f"C{j}",
                capsize=3,
                label=f"FEM-LD, {noise} noise (1 SE of the mean)" if k == 0 else None,
            )
            ax2.annotate(
                f"{B}",
                (x, (o["mean"] + o["sem"]) / theory),
                xytext=(0, 3),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                color=f"C{j}",
            )
            lo = min(lo, (o["mean"] - o["sem"]) / theory)
            hi = max(hi, (o["mean"] + o["sem"]) / theory)
            print(
                f"(b) n={n:2d} {noise:10s}: {o['mean'] / theory:.4f} +/- {o['sem'] / theory:.4f}"
                f" x theory; exact discrete {ex / theory:.4f}; "
                f"{(o['mean'] - ex) / o['sem']:+.2f} SE"
            )
    ax2.set_xticks(ns, [str(n) for n in ns])
    ax2.minorticks_off()
    ax2.set_xlabel("elements n")
    ax2.set_ylabel(r"$\langle w(L/2)^2\rangle\,/\,(k_BT L^3/48EI)$")
    ax2.set_title("(b) noise models vs exact (numbers: filaments)")
    ax2.legend(fontsize=8, loc="lower right")
    pad = 0.08 * (hi - lo)  # every point and error bar inside the axes
    ax2.set_ylim(lo - pad, hi + pad)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    print(f"figure written to {out} ({time.perf_counter() - t0:.1f} s)")
    return out


if __name__ == "__main__":
    main()
