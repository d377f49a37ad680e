"""Fig. 6 of the FEM-LD paper: net plate force vs time at gamma = 0.02 %, with and without noise.

The network of Fig. 5 is held at ``gamma = 2e-4`` from the affinely sheared start.  Without
thermal noise the force relaxes quickly to the static value (femld's Newton solution; the
OpenSees value on the same mesh is drawn too when ``openseespy`` is installed, as the paper did
with Abaqus).  With noise (``kT = 1``, 4 members) the running average of ``F`` takes much
longer to settle and settles elsewhere: entropy dominates at this strain.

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
    net = sheared(paper_network(), GAMMA)
    scene = paper_scene(net, tstar=tstar, steps=steps, ensemble=4, seed=11, sample_every=1)
    cold = scene.model_copy(update={"model": net.model_copy(update={"bath": None})})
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
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for res, lab, c in ((hot_res, "with thermal noise", "C3"), (cold_res, "without noise", "C0")):
        F = res.samples["shear_force"].mean(axis=1)
        run = np.cumsum(F) / np.arange(1, len(F) + 1)
        ax.plot(res.times * to_tstar, F, color=c, lw=0.5, alpha=0.35)
        ax.plot(res.times * to_tstar, run, color=c, lw=2, label=f"{lab}: running average")
    ax.axhline(F_static, color="k", ls="--", lw=1, label=f"static, femld Newton: {F_static:.4g}")
    if F_ops is not None:
        ax.axhline(F_ops, color="C2", ls=":", lw=2, label=f"static, OpenSees: {F_ops:.4g}")
    # the instantaneous force swings far beyond its mean: frame the running averages
    runs = [
        np.cumsum(r.samples["shear_force"].mean(axis=1)) / np.arange(1, len(r.times) + 1)
        for r in (hot_res, cold_res)
    ]
    lo = min(F_static, *(x[len(x) // 20 :].min() for x in runs))
    hi = max(F_static, *(x[len(x) // 20 :].max() for x in runs))
    pad = 0.5 * (hi - lo) + 1e-9
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("t* = pi^4 t EI / (xi L^4)")
    ax.set_ylabel("<F> (kT / L)")
    ax.set_title(f"plate force at gamma = {GAMMA:g} (network of Fig. 5)")
    ax.legend(fontsize=8)
    out = save_figure(fig, args.out)
    s_hot = hot_res.summary["observables"]["shear_force"]
    s_cold = cold_res.summary["observables"]["shear_force"]
    print(f"gamma = {GAMMA:g}, t* = {tstar:g}, {steps} steps, runs took {wall:.1f} s")
    print(f"thermal  <F> = {s_hot['mean']:.5g} +/- {s_hot['sem']:.2g}")
    print(f"athermal <F> = {s_cold['mean']:.5g} (dynamics), static Newton {F_static:.6g}")
    if F_ops is not None:
        print(f"OpenSees static (linear transformation) F = {F_ops:.6g}")
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
