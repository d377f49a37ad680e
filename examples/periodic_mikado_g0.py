"""Linear shear modulus G0 of periodic Mikado networks against the cell size.

Mikado networks at the paper's density (20 filaments of length 2.5 L per 3 L x 3 L, F-ATP-actin
at 120 nm mesh size: EI = 100 kT L, EA = 1e6 kT / L, elements <= 0.3 L; reduced units, lengths
in L) are built in periodic (Lees--Edwards) cells of side W = 2, 3, 4, 6, 8 and 10 L
(``femld.networks.mikado(..., periodic=True)``): no edges, no clipping, every filament welded
at its crossings with all the others' images.  G0 is the exact linear modulus of each network
(``femld.networks.periodic.periodic_modulus``, energy per area, kT / L^2), averaged over many
seeds per size because it varies by about 50 % from network to network.  Without clipping the
periodic cell holds more filament length per area (rho = 5.56 / L) than the paper's clipped box.

The table gives the mean, its standard error, the affine bound and the mean connectivity.  The
fit ``G0(W) = G0(inf) + A W^-p`` (weighted least squares; for every trial ``G0(inf)`` a
log-log line through ``G0(W) - G0(inf)``, the best one kept) extrapolates to the infinite
network and prints the range of ``G0(inf)`` within one standard error (chi^2 + 1).  Small
cells are stiffer: a filament 2.5 L long reaches around a 2 L cell and meets the images of
the others many times.  G0 halves from W = 2 L to 10 L, and the decrease slows from about
W = 6 L (2.4 filament lengths); with the network-to-network scatter of G0 (standard errors of
5-12 %) the exponent ``p`` and ``G0(inf)`` are only loosely fixed, so the range printed
matters more than the best value.

Usage::

    python examples/periodic_mikado_g0.py [--quick | --smoke] [--out figures/periodic_g0.png]
"""

from __future__ import annotations

import time

import numpy as np
from network_common import mode_parser, save_figure

from femld.networks import network_stats
from femld.networks.mikado import mikado
from femld.networks.paper import paper_material
from femld.networks.periodic import affine_modulus, periodic_modulus

#: the paper's network: filaments per area [1/L^2], filament length and element size [L]
DENSITY = 20 / 9
LENGTH = 2.5
ELEMENT = 0.3
SIZES = (2.0, 3.0, 4.0, 6.0, 8.0, 10.0)


def measure(W: float, seeds: int) -> dict:
    """G0, G_affine and z of ``seeds`` periodic networks in a ``W x W`` cell."""
    G0, Gaff, z, failed = [], [], [], 0
    for seed in range(seeds):
        try:
            spec = mikado(
                density=DENSITY,
                length=LENGTH,
                box=(W, W),
                seed=seed,
                element_size=ELEMENT,
                material=paper_material("ATP-120nm"),
                periodic=True,
            )
        except ValueError:  # no cluster spans this cell
            failed += 1
            continue
        G0.append(periodic_modulus(spec))
        Gaff.append(affine_modulus(spec))
        z.append(network_stats(spec).connectivity)
    G0 = np.asarray(G0)
    return {
        "W": W,
        "n": round(DENSITY * W * W),
        "seeds": len(G0),
        "failed": failed,
        "G0": float(G0.mean()),
        "sem": float(G0.std(ddof=1) / np.sqrt(len(G0))),
        "Gaff": float(np.mean(Gaff)),
        "z": float(np.mean(z)),
    }


def fit_power(rows: list[dict]) -> dict:
    """Weighted fit ``G0(W) = G_inf + A W^-p`` by a profile over ``G_inf``.

    For each trial ``G_inf`` (up to two standard errors above the smallest mean, since the
    largest cells scatter about the plateau) the correction ``G0 - G_inf`` of the points above
    it is fitted by a weighted straight line in log-log (weights ``dev / sem``, the log error
    being ``sem / dev``); the trial with the least chi^2 of ``G0`` itself, over all points,
    wins.  Returns ``G_inf``, ``A``, ``p``, ``chi2`` and the range of ``G_inf`` within
    ``chi2_min + 1`` (one standard error).
    """
    W = np.array([r["W"] for r in rows])
    G = np.array([r["G0"] for r in rows])
    sem = np.array([r["sem"] for r in rows])
    best, chi = None, []
    k = int(np.argmin(G))
    trials = np.linspace(0.0, G[k] + 2.0 * sem[k], 801)
    for g in trials:
        dev = G - g
        up = dev > 0
        if up.sum() < 2:
            chi.append(np.inf)
            continue
        c = np.polyfit(np.log(W[up]), np.log(dev[up]), 1, w=dev[up] / sem[up])
        model = g + np.exp(c[1]) * W ** c[0]
        chi.append(float(np.sum(((model - G) / sem) ** 2)))
        if best is None or chi[-1] < best["chi2"]:
            best = {"G_inf": float(g), "A": float(np.exp(c[1])), "p": float(-c[0]), "chi2": chi[-1]}
    ok = trials[np.asarray(chi) <= best["chi2"] + 1.0]
    best["range"] = (float(ok.min()), float(ok.max()))
    return best


def main(argv=None):
    args = mode_parser(__doc__, "figures/periodic_g0.png").parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = 3 if args.smoke else (12 if args.quick else 32)
    sizes = SIZES[:4] if args.smoke else SIZES
    t0 = time.perf_counter()
    rows = [measure(W, seeds) for W in sizes]
    fit = fit_power(rows)
    G_inf, A, p = fit["G_inf"], fit["A"], fit["p"]
    print(
        f"periodic Mikado networks, {DENSITY:.4g} filaments / L^2 of length {LENGTH} L, "
        f"EI = 100, EA = 1e6; G in kT / L^2"
    )
    print(
        f"{'W/L':>5} {'filaments':>9} {'seeds':>5} {'<G0>':>10} {'sem':>9} {'<G_aff>':>10} "
        f"{'G0/G_aff':>8} {'z':>6}"
    )
    for r in rows:
        print(
            f"{r['W']:5.1f} {r['n']:9d} {r['seeds']:5d} {r['G0']:10.4g} {r['sem']:9.3g} "
            f"{r['Gaff']:10.4g} {r['G0'] / r['Gaff']:8.4f} {r['z']:6.3f}"
            + (f"  ({r['failed']} seeds without a spanning cluster)" if r["failed"] else "")
        )
    lo, hi = fit["range"]
    print(
        f"fit G0(W) = G0(inf) + A W^-p: G0(inf) = {G_inf:.4g} (chi2 + 1 range {lo:.4g} - "
        f"{hi:.4g}), A = {A:.4g}, p = {p:.2f}, chi2 = {fit['chi2']:.2f} for {len(rows)} sizes"
    )
    W = np.array([r["W"] for r in rows])
    G = np.array([r["G0"] for r in rows])
    sem = np.array([r["sem"] for r in rows])
    dev = G - G_inf

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    n_seeds = min(r["seeds"] for r in rows)
    a1.errorbar(
        1.0 / W, G, yerr=sem, fmt="o", color="C0", capsize=3,
        label=f"mean over networks, error bars 1 SE (>= {n_seeds} seeds per size)",
    )  # fmt: skip
    x = np.linspace(0.02, 1.05 / W.min(), 100)
    a1.plot(
        x,
        G_inf + A * x**p,
        "-",
        color="C1",
        label=f"fit $G_0(\\infty) + A W^{{-{p:.2f}}}$: $G_0(\\infty)$ = {G_inf:.3g} "
        f"(1 SE range {lo:.3g} - {hi:.3g})",
    )
    a1.axhspan(lo, hi, color="C1", alpha=0.15, lw=0, label=r"$G_0(\infty)$ range ($\chi^2$ + 1)")
    a1.set_xlabel(r"$1 / W$  [1/$L$]")
    a1.set_ylabel(r"$G_0$  [$k_BT / L^2$]")
    a1.set_xlim(0.0, None)
    a1.set_title("(a) linear modulus against inverse cell size", fontsize=10)
    a1.legend(fontsize=8, loc="upper left")
    up = dev > 0  # the points below the plateau have no place on a log scale
    a2.errorbar(
        W[up], dev[up], yerr=np.minimum(sem, 0.9 * dev)[up], fmt="o", color="C0", capsize=3,
        label="1 SE of $G_0(W)$",
    )  # fmt: skip
    # where the points lie across the fitted G0(inf)'s own 1 SE range (not in the bars)
    span = up & (G - hi > 0)
    a2.vlines(W[span] * 1.04, (G - hi)[span], (G - lo)[span], color="0.5", lw=2, alpha=0.5,
              label=r"shift over the $G_0(\infty)$ range")  # fmt: skip
    a2.loglog(W, A * W**-p, "-", color="C1", label=f"$A\\, W^{{-{p:.2f}}}$")
    a2.set_xlabel(r"$W$  [$L$]")
    a2.set_ylabel(r"$G_0(W) - G_0(\infty)$  [$k_BT / L^2$]")
    a2.set_title(f"(b) finite-size correction (fitted $G_0(\\infty)$ = {G_inf:.3g})", fontsize=10)
    a2.legend(fontsize=8)
    path = save_figure(fig, args.out)
    print(f"{time.perf_counter() - t0:.1f} s; figure written to {path}")


if __name__ == "__main__":
    main()
