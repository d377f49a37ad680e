"""Fig. 5 of the FEM-LD paper: a random crosslinked actin network under simple shear.

Draws the paper-sized network (``femld.networks.paper.paper_network``) with its boundary
conditions (clamped bottom, rigid top plate moved by ``Delta = gamma H``) and, beside it, the
athermal equilibrium at ``gamma = 20 %`` (co-rotational beams), with crosslinks marked.

Usage::

    python examples/network_fig5_drawing.py [--smoke] [--out figures/network_fig5.png]
"""

from __future__ import annotations

from pathlib import Path

from network_common import mode_parser, paper_network

import femld
from femld.networks import draw_network, network_stats
from femld.networks.shear import athermal_response, sheared


def main(argv=None):
    args = mode_parser(__doc__, "figures/network_fig5.png").parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    net = paper_network()
    print(network_stats(net))
    gamma = 0.05 if args.smoke else 0.2
    strains = [gamma] if args.smoke else [0.02, 0.05, 0.1, gamma]
    *_, (g, F, afn, q) = athermal_response(net, strains)
    model = femld.Model.from_spec(sheared(net, g))
    x = model.full(q[None])[0].reshape(-1, model.node_dofs)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 5))
    draw_network(sheared(net, g), ax=a, box=(0, 0, 3, 3))
    a.set_title(f"reference network ({model.n_elements} elements)")
    draw_network(model, ax=b, x=x, box=(0, 0, 3, 3), show_reference=True)
    b.set_title(f"athermal equilibrium at gamma = {g:g}\n(Afn = {afn:.2f})", fontsize=10)
    from matplotlib.lines import Line2D

    # one x and y range for both panels (the sheared network reaches beyond the box)
    xs, ys = [*a.get_xlim(), *b.get_xlim()], [*a.get_ylim(), *b.get_ylim()]
    lims = (min(xs), max(xs)), (min(ys), max(ys))
    key = [
        Line2D([], [], color="C0", lw=1.2, label="filaments"),
        Line2D([], [], color="k", marker="o", ms=3, lw=0, label="crosslinks"),
        Line2D([], [], color="0.5", ls=":", lw=1, label="3 L x 3 L box"),
        Line2D([], [], color="0.45", lw=4, label="clamped bottom / rigid top plate"),
    ]
    for ax in (a, b):
        ax.set_xlim(*lims[0])
        ax.set_ylim(*lims[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x / L")
        ax.set_ylabel("y / L")
    key.append(Line2D([], [], color="0.8", lw=1.2, label="reference network (right)"))
    fig.legend(handles=key, fontsize=8, loc="lower center", ncol=len(key), frameon=False)

    fig.tight_layout(rect=(0, 0.05, 1, 1))  # room for the legend below the panels
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    print(f"plate force at gamma = {g:g}: {F:.6g} (tau = {F / 9:.6g})")
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
