"""Fig. 10 of the FEM-LD paper: chemical state (ATP/ADP) and twist of the filaments.

The network of Fig. 5 (L = 120 nm) with three materials: F-ATP-actin (EI/(kT L) = 100,
EA L/kT = 1e6), F-ADP-actin (75, 8.4e5) and F-ATP-actin with twist-bend coupling (Eq. 20,
``beam2d-twistbend``, twist locked by the crosslinks: EI = L_B kT = 100.95 from L_p = 12 um,
L_T = 1.4 um, L_TB = 0.4 um).  All stresses are normalised by the ATP network's G0.

Usage::

    python examples/network_fig10_materials.py [--quick | --smoke]
"""

from __future__ import annotations

from network_common import mode_parser, paper_network, paper_scene, save_figure, settings

from femld.materials import twist_bend_material
from femld.networks.shear import strain_sweep


def materials():
    tb = twist_bend_material("F-ATP-actin", 120e-9)
    tb = tb.model_copy(update={"EA": 1e6})  # the paper's EA L/kT for all three
    return [
        ("F-ATP-actin", dict(material="ATP-120nm")),
        ("F-ADP-actin", dict(material="ADP-120nm")),
        (
            f"F-ATP-actin, twist + bending (locked, EI = {tb.EI:.5g})",
            dict(material=tb, element="beam2d-twistbend", element_options={"twist": "locked"}),
        ),
    ]


def main(argv=None):
    args = mode_parser(__doc__, "figures/network_fig10.png").parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = settings(args)
    fig, ax = plt.subplots(figsize=(7, 5))
    G_ref = None
    for k, (label, kw) in enumerate(materials()):
        net = paper_network(**kw)
        scene = paper_scene(net, steps=cfg["steps"], ensemble=cfg["ensemble"], seed=7)
        table = strain_sweep(scene, cfg["strains"])
        G_ref = table.G0 if G_ref is None else G_ref
        g = table.column("gamma")
        tau, sem = table.best()  # zero-variance estimate under the exact sampler
        ath = table.column("tau_athermal")
        # the twist-bend series nearly coincides with the ATP one: dashed, open markers and a
        # small offset in gamma keep both visible
        style = {"ls": "--", "mfc": "none", "shift": 1.06} if k == 2 else {"ls": "-", "shift": 1.0}
        ax.loglog(g, ath / G_ref, style["ls"], color=f"C{k}", lw=1.2, label=f"{label} (athermal)")
        pos = tau > 0
        ax.errorbar(
            g[pos] * style["shift"],
            tau[pos] / G_ref,
            yerr=sem[pos] / G_ref,
            fmt="o",
            color=f"C{k}",
            mfc=style.get("mfc", f"C{k}"),
            ms=4,
            capsize=2,
            label=f"{label} (thermal, 1 SE)",
        )
        print(f"{label}: G0 = {table.G0:.6g} ({table.G0 / G_ref:.4f} of ATP)")
        print(table.format())
    ax.set_xlabel("shear strain gamma (dimensionless)")
    ax.set_ylabel("shear stress tau / G0(F-ATP-actin) (dimensionless)")
    ax.set_title(
        f"lines: athermal; markers: thermal, metropolis zero-variance estimate (t* = 8, "
        f"{cfg['ensemble']} runs of {cfg['steps']} steps)",
        fontsize=8,
    )
    ax.legend(fontsize=8)
    out = save_figure(fig, args.out)
    print(f"figure written to {out}")


if __name__ == "__main__":
    main()
