"""A random 3D network in a periodic cube: statistics, linear shear modulus and a drawing.

Builds a welded network (``crosslink="rigid"``) and a spring-linked one of the same filaments
(``femld.networks.random_network_3d``), prints what the generator dropped, the network
statistics and the exact linear shear modulus ``G0`` of each
(``femld.networks.periodic.periodic_modulus``), and draws the welded network folded into its
cell.  Reduced units: filament length ``L = 1``, ``kT = 1``; the paper's actin
(``EI = 100 kT L``, ``EA = 1e6 kT / L``), so ``G0`` is in ``kT / L^3``.

Usage::

    python examples/network3d.py [--out figures/network3d.png]   (README figure: --out docs/...)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from femld import Model
from femld.networks import draw_network_3d, network_stats_3d, random_network_3d
from femld.networks.periodic import periodic_modulus


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="figures/network3d.png", help="figure path")
    p.add_argument("--seed", type=int, default=2)
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    common = dict(density=40.0, box=1.5, capture_distance=0.06, seed=args.seed)
    specs = {}
    for kind, extra in (("rigid", {}), ("spring", {"k": 1e3, "k_bend": 1.0})):
        t0 = time.perf_counter()
        spec, rep = random_network_3d(crosslink=kind, report=True, **common, **extra)
        t_gen = time.perf_counter() - t0
        t0 = time.perf_counter()
        model = Model.from_spec(spec)
        t_compile = time.perf_counter() - t0
        G0 = periodic_modulus(model)
        print(f"== {kind} crosslinks (generated in {t_gen:.2f} s, compiled in {t_compile:.2f} s)")
        print(f"dropped {rep.n_dropped} of {rep.n_drawn} filaments outside the percolating cluster")
        print(network_stats_3d(spec))
        print(f"G0 = {G0:.6g} kT/L^3\n")
        specs[kind] = spec
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    draw_network_3d(specs["rigid"], ax=ax, linewidth=0.7, crosslink_size=3)
    st = network_stats_3d(specs["rigid"])
    ax.set_title(
        f"{st.n_filaments} filaments of length L, {st.n_crosslinks} welds, mesh size "
        f"$\\ell_m = \\sqrt{{3/\\rho}}$ = {st.mesh_size:.2f} L, mean crosslink spacing "
        f"$l_c$ = {st.mean_crosslink_spacing:.2f} L\n(periodic cell {common['box']} L, "
        f"{common['density']:g} filaments per L$^3$; $\\rho$: length per volume)",
        fontsize=10,
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130, bbox_inches="tight")
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
