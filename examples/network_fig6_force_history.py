"""Fig. 6 of the FEM-LD paper: net plate force vs time at gamma = 0.02 %, with and without noise.

The network of Fig. 5 is held at ``gamma = 2e-4``.  Without thermal noise the force relaxes
from the affinely sheared start to the static value (``implicit`` relaxation dynamics; femld's
Newton solution; the OpenSees value on the same mesh is drawn too when ``openseespy`` can
load, as the paper did with Abaqus).  With noise (``kT = 1``, 4 members) the exact sampler
(``metropolis`` at the paper's dt, equilibrium start) gives the thermal average: the plain
running average of ``F`` swings widely (the junctions carry the stiff stretching), the
zero-variance estimate of the same mean settles within a few t*; entropy sets it far from
the athermal force at this strain.  The thermal curve's time axis is the sampler's (steps x
dt): the Metropolis chain's static averages are exact, its time correlations approximate.

Usage::

    python examples/network_fig6_force_history.py [--quick | --smoke]
"""

from __future__ import annotations

import time

import numpy as np
from network_common import mode_parser, paper_network, paper_scene, save_figure

import femld
from femld.networks.shear import athermal_response, sheared

GAMMA = 2e-4


def main(argv=None):
    args = mode_parser(__doc__, "figures/network_fig6.png").parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tstar, steps = (1.0, 60) if args.smoke else ((8.0, 400) if args.quick else (24.0, 1200))
    B = 4 if args.smoke or args.quick else 8
    net = sheared(paper_network(), GAMMA)
    scene = paper_scene(net, tstar=tstar, steps=steps, ensemble=B, seed=11, sample_every=1)
    # without a bath: relaxation dynamics from the affine start (implicit, theta = 1)
    cold_net = net.model_copy(update={"bath": None})
    cold = paper_scene(cold_net, tstar=tstar, steps=steps, ensemble=1, seed=11, sample_every=1)
    t0 = time.perf_counter()
    hot_res = femld.run_scene(scene)
    cold_res = femld.run_scene(cold)
    wall = time.perf_counter() - t0
    (_, F_static, _, _), *_ = athermal_response(net, [GAMMA])
    F_ops = None
    try:
        from femld.validation.opensees import opensees_shear

        F_ops = opensees_shear(net, GAMMA, transformation="Linear").F
    except ImportError:
        pass
    EI = net.filaments[0].material.EI
    to_tstar = np.pi**4 * EI  # t* = pi^4 t EI / (xi L^4)
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(13, 5.4))
    series = (
        (hot_res, "shear_force", "with thermal noise (metropolis), plain", "C3"),
        (hot_res, "shear_force:zv", "with thermal noise, zero-variance estimate", "C1"),
        (cold_res, "shear_force", "without noise (relaxation, implicit)", "C0"),
    )
    for z, (res, key, lab, c) in enumerate(series):
        F = res.samples[key].mean(axis=1)
        run = np.cumsum(F) / np.arange(1, len(F) + 1)
        ax.plot(res.times * to_tstar, F, color=c, lw=0.5, alpha=0.35)
        # the zero-variance average lies on the athermal lines' scale: drawn last, on top
        ax.plot(
            res.times * to_tstar, run, color=c, lw=2.5 if key.endswith(":zv") else 2,
            zorder=5 if key.endswith(":zv") else 3 + z, label=f"{lab}: running average",
        )  # fmt: skip
    ax.axhline(F_static, color="k", ls="--", lw=1, label=f"static, femld Newton: {F_static:.4g}")
    if F_ops is not None:
        ax.axhline(F_ops, color="C2", ls=":", lw=2, label=f"static, OpenSees: {F_ops:.4g}")
    # the instantaneous force swings far beyond its mean: frame the running averages
    runs = [
        np.cumsum(r.samples[k].mean(axis=1)) / np.arange(1, len(r.times) + 1)
        for r, k, _, _ in series
    ]
    lo = min(F_static, *(x[len(x) // 20 :].min() for x in runs))
    hi = max(F_static, *(x[len(x) // 20 :].max() for x in runs))
    pad = 0.5 * (hi - lo) + 1e-9
    ax.set_ylim(lo - pad, hi + pad)
    # (b) the same runs on the scale of the athermal force: the zero-variance average over the
    # samples after the burn-in (the summary's), with the members' spread as its 1 SE band
    after = hot_res.times >= scene.run.burn_in
    Fm = hot_res.samples["shear_force:zv"][after]  # (n, B)
    per = np.cumsum(Fm, axis=0) / np.arange(1, len(Fm) + 1)[:, None]
    run, band = per.mean(axis=1), per.std(axis=1, ddof=1) / np.sqrt(B)
    ta = hot_res.times[after] * to_tstar
    zoom.fill_between(ta, run - band, run + band, color="C1", alpha=0.25, lw=0)
    s_end = hot_res.summary["observables"]["shear_force:zv"]
    zoom.plot(
        ta, run, color="C1", lw=2,
        label=f"with thermal noise, zero-variance estimate: average from the burn-in on, "
        f"1 SE band ({B} runs); final {s_end['mean']:.3g} +/- {s_end['sem']:.2g}",
    )  # fmt: skip
    # the relaxation is deterministic: its force itself, not a running average
    zoom.plot(
        cold_res.times * to_tstar,
        cold_res.samples["shear_force"][:, 0],
        color="C0",
        lw=2,
        label="without noise (relaxation, implicit): force",
    )
    zoom.axhline(F_static, color="k", ls="--", lw=1, label="static (athermal) force")
    z = np.concatenate([(run - band)[len(run) // 10 :], (run + band)[len(run) // 10 :], [F_static]])
    zpad = 0.3 * (z.max() - z.min()) + 1e-9
    zoom.set_ylim(z.min() - zpad, z.max() + zpad)
    zoom.set_xlabel(r"$t^* = \pi^4 t EI / (\xi L^4)$ (thermal: sampler time, steps x dt)")
    zoom.set_ylabel(r"plate force $F$ [$k_BT / L$]")
    zoom.set_title("(b) zoom: zero-variance estimate and relaxation", fontsize=10)
    zoom.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    ax.set_xlabel(r"$t^* = \pi^4 t EI / (\xi L^4)$ (thermal: sampler time, steps x dt)")
    ax.set_ylabel(r"plate force $F$ [$k_BT / L$]")
    ax.set_title(
        rf"(a) plate force at $\gamma$ = {GAMMA:g} (network of Fig. 5; thermal: mean of {B} runs)",
        fontsize=10,
    )
    # below the axes: the running averages it would cover are the point of the panel
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    out = save_figure(fig, args.out)
    s_hot = hot_res.summary["observables"]["shear_force"]
    s_zv = hot_res.summary["observables"]["shear_force:zv"]
    s_cold = cold_res.summary["observables"]["shear_force"]
    print(f"gamma = {GAMMA:g}, t* = {tstar:g}, {steps} steps, runs took {wall:.1f} s")
    print(f"thermal  <F> = {s_hot['mean']:.5g} +/- {s_hot['sem']:.2g} (plain)")
    print(
        f"thermal  <F> = {s_zv['mean']:.5g} +/- {s_zv['sem']:.2g} (zero-variance), acceptance "
        f"{hot_res.summary['acceptance']:.3f}"
    )
    print(f"athermal <F> = {s_cold['mean']:.5g} (dynamics), static Newton {F_static:.6g}")
    if F_ops is not None:
        print(f"OpenSees static (linear transformation) F = {F_ops:.6g}")
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
