"""Fig. 5 of the FEM-LD paper: a random crosslinked actin network under simple shear.

Draws the paper-sized network (``femld.networks.paper.paper_network``) with its boundary
conditions (clamped bottom, rigid top plate moved by ``Delta = gamma H``) and, beside it, the
athermal equilibrium at ``gamma = 20 %`` (co-rotational beams), with crosslinks marked.

Usage::

    python examples/network_fig5_drawing.py [--smoke] [--out figures/network_fig5.png]
"""

from __future__ import annotations

from network_common import mode_parser, paper_network, save_figure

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
    for ax in (a, b):
        ax.set_aspect("equal")
        ax.set_xlabel("x / L")
        ax.set_ylabel("y / L")
    out = save_figure(fig, args.out)
    print(f"plate force at gamma = {g:g}: {F:.6g} (tau = {F / 9:.6g})")
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
