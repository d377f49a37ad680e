"""Commands ``femld shear`` (strain sweep of a network scene) and ``femld network`` (generate).

``femld shear SCENE --strains 1e-4:0.5:15 --out DIR`` writes ``DIR/shear.csv`` (columns
``gamma, tau, tau_sem, afn, tau_athermal, afn_athermal, tau_over_G0, tau_athermal_over_G0,
tau_zv, tau_zv_sem, tau_zv_over_G0, acceptance``) and ``DIR/shear.json`` (the same rows plus
``G0``, ``H``, ``start`` and the run settings).  ``tau_zv`` is the zero-variance estimate of
the thermal stress, computed where the scene's integrator samples exactly (``metropolis``);
otherwise it is NaN and a one-line warning says why.

``femld network mikado|lattice|paper ... -o network.yaml`` writes a network scene that ``femld
shear``, ``femld run`` and ``femld solve`` accept; with a bath (``--kT``, always for ``paper``)
it carries the thermal run of :func:`femld.networks.paper.paper_scene` (``--tstar``,
``--steps``, ``--ensemble``), so that ``femld network mikado --kT 1 -o net.yaml`` followed by
``femld shear net.yaml --strains 1e-4:0.5:15 --out DIR`` runs as written.

``femld network mikado --periodic ...`` (or ``lattice --periodic``) writes a periodic
(Lees--Edwards) cell instead of the sheared box: ``model.periodic: {box: [W, H], gamma}`` with
``--box`` as the cell and ``--gamma`` as its strain, no plates.  Such a scene observes
``stress_xy`` (also with ``estimator: zero-variance`` where the thermal run samples exactly)
and ``energy`` in place of the plate observables, which need ``model.shear``.  ``femld
shear`` sweeps such a cell through ``model.periodic.gamma``: ``tau`` is the virial
``stress_xy``, ``H`` the cell's ``Ly``, ``G0`` :func:`femld.networks.periodic.periodic_modulus`,
and the non-affinity columns (Eq. 19, measured from a clamped bottom) are NaN.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..scene import Scene
from .common import _load, _warn, read_partial, write_atomic

__all__ = ["add_network_commands", "parse_strains"]


def parse_strains(text: str) -> list[float]:
    """``a,b,c`` (a list) or ``lo:hi:n`` (``n`` log-spaced levels from ``lo`` to ``hi``)."""
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            lo_f, hi_f, n_i = float(lo), float(hi), int(n)
            if not (0 < lo_f < hi_f and n_i >= 2):
                raise ValueError
            return [float(g) for g in np.geomspace(lo_f, hi_f, n_i)]
        vals = [float(v) for v in text.split(",") if v.strip()]
        if not vals:
            raise ValueError
        return vals
    except ValueError:
        raise SceneError(
            f"--strains {text!r}: give a comma-separated list (1e-4,1e-3,0.01) or lo:hi:n "
            "with 0 < lo < hi and n >= 2 log-spaced levels (1e-4:0.5:15)"
        ) from None


def cmd_shear(args) -> int:
    import hashlib

    from ..networks.shear import strain_sweep

    scene = _load(args.scene)
    strains = parse_strains(args.strains)
    thermal = not args.athermal_only
    out = Path(args.out)
    fingerprint = hashlib.sha256(scene.to_json().encode()).hexdigest()[:16]
    done = None
    if args.resume:
        done = _partial_table(out, fingerprint)

    def write(table) -> None:
        """shear.csv and shear.json of the table so far, each replaced atomically."""
        table.meta["scene_fingerprint"] = fingerprint
        write_atomic(out / "shear.csv", table.to_csv())
        write_atomic(out / "shear.json", table.to_json() + "\n")

    written = []

    def keep(table) -> None:
        write(table)
        written.append(len(table.meta["thermal_done"]))

    try:
        table = strain_sweep(
            scene,
            strains,
            thermal=thermal,
            athermal=not args.no_athermal,
            progress=not args.quiet,
            done=done,
            on_level=keep,
        )
    except KeyboardInterrupt:
        kept = written[-1] if written else 0
        print(
            f"femld: the sweep was interrupted; {kept} of {len(strains)} thermal levels are kept "
            f'in {out / "shear.json"} ("complete": false); `femld shear {args.scene} '
            f"--strains {args.strains} --out {args.out} --resume` runs the others",
            file=sys.stderr,
        )
        raise
    write(table)
    for w in table.meta["warnings"]:  # also under --quiet: they qualify the numbers written
        print(f"femld: warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(table.format())
        if thermal:
            print(
                f"thermal runs start: {table.meta['start']}; estimator: {table.meta['estimator']}"
            )
        print(f"table: {out / 'shear.csv'}, {out / 'shear.json'}")
    return 0


def _partial_table(out: Path, fingerprint: str):
    """The interrupted sweep's table in ``out`` to resume (:func:`.common.read_partial`)."""
    from ..networks.shear import ShearTable

    def info(table) -> dict:
        return {**table.meta, "fingerprint": table.meta.get("scene_fingerprint")}

    return read_partial(out / "shear.json", ShearTable.from_json, info, fingerprint, "sweep")


def _material(args):
    from ..scene import Material

    return Material(EI=args.EI, EA=args.EA)


#: a generated network above this many elements is reported before it is written
LARGE_NETWORK = 10_000


def _finish(args, spec):
    from ..scene import SimpleShear, ThermalBath

    update = {}
    if args.frame != "fixed":
        update["element_options"] = {**spec.element_options, "frame": args.frame}
    if args.kT is not None:
        update["bath"] = ThermalBath(kT=args.kT, xi=1.0, noise="consistent")
    if args.gamma is not None and spec.periodic is not None:
        update["periodic"] = spec.periodic.model_copy(update={"gamma": float(args.gamma)})
    elif args.gamma is not None:
        base = spec.shear.model_dump() if spec.shear is not None else {}
        update["shear"] = SimpleShear(**{**base, "gamma": args.gamma})
    return spec.model_copy(update=update) if update else spec


#: a generated thermal scene's Metropolis pilot runs up to this many free DOFs (a few seconds)
PILOT_MAX_DOFS = 20_000
#: below this pilot acceptance the generated scene's chains hardly move: a warning says so
LOW_PILOT = 0.2


def _pilot(scene: Scene) -> float | None:
    """The pilot acceptance of a generated metropolis scene at its dt (None where there is no
    such sampler or the model is too large for a quick pilot); warned about when low."""
    it = scene.integrator
    if it is None or it.type != "metropolis":
        return None
    model = scene.compile()
    if model.n_red > PILOT_MAX_DOFS:
        return None
    from ..integrators.metropolis import pilot_acceptance

    acc = pilot_acceptance(model, it.dt, it.options.get("theta"))
    if acc < LOW_PILOT:
        _warn(
            f"the generated scene's metropolis dt = {it.dt:.4g} accepted {acc:.2f} of the "
            f"proposals of a short pilot (below {LOW_PILOT}): its chains will hardly move in "
            "the run, and femld run will say the averages have not mixed; `femld validate "
            "<scene>` recommends a dt (a smaller dt needs proportionally more steps)"
        )
    return acc


def _header(scene: Scene, args, pilot: float | None = None) -> str:
    """YAML comment lines that say where the run settings of a generated scene come from."""
    if scene.model.periodic is not None and scene.integrator is None:
        return (
            "# Generated by `femld network --periodic` without a bath: a zero-temperature\n"
            "# periodic (Lees-Edwards) cell at strain model.periodic.gamma for `femld solve`\n"
            "# and `femld shear --athermal-only` (the strain sweep sets model.periodic.gamma);\n"
            "# femld.networks.periodic.periodic_modulus gives its linear shear modulus.  Give\n"
            "# --kT for a thermal run.\n"
        )
    if scene.integrator is None:
        return (
            "# Generated by `femld network` without a bath: a zero-temperature scene for\n"
            "# `femld solve` and `femld shear --athermal-only`; give --kT for a thermal run.\n"
        )
    it, run = scene.integrator, scene.run
    return (
        "# Generated by `femld network`.  integrator, run and observe are the defaults of\n"
        "# femld.networks.paper.paper_scene: the paper's run length t* = pi^4 t EI / (xi L^4)\n"
        f"# = {args.tstar:g} (EI the smallest bending rigidity) in {args.steps} steps "
        f"(dt = {it.dt:.4g}),\n"
        f"# {run.ensemble} ensemble members, the first quarter discarded as burn-in.  The\n"
        f"# {it.type} integrator samples exp(-U/kT) exactly at any dt, so the\n"
        "# zero-variance keys (':zv') are valid; its acceptance falls as dt grows"
        + (
            f";\n# a short pilot at this dt accepted {pilot:.2f} of its proposals"
            + (" (low: the chains will hardly move)" if pilot < LOW_PILOT else "")
            if pilot is not None
            else ""
        )
        + ";\n# `femld validate` recommends a dt.\n"
    )


def cmd_network(args) -> int:
    from ..networks.lattice import triangular_lattice
    from ..networks.mikado import mikado, network_stats
    from ..networks.paper import paper_network, paper_scene
    from ..scene import ObservableSpec

    for name, example in (("tstar", "8"), ("steps", "400"), ("ensemble", "4")):
        if getattr(args, name) <= 0:
            raise SceneError(
                f"--{name} {getattr(args, name)}: the thermal run of the generated scene needs "
                f"a positive value; give e.g. --{name} {example}"
            )
    run = {"tstar": args.tstar, "steps": args.steps, "ensemble": args.ensemble}
    if args.periodic and args.kind == "paper":
        raise SceneError(
            "--periodic: the paper's network is a sheared box; use `femld network mikado "
            "--periodic` (or lattice) for a periodic cell"
        )
    if args.periodic:
        spec = _periodic_spec(args)
    elif args.kind == "paper":
        spec = paper_network(seed=args.seed, material=args.material)
        if args.gamma is not None:
            from ..networks.shear import sheared

            spec = sheared(spec, args.gamma)
    else:
        from ..scene import SimpleShear

        shear = SimpleShear(gamma=0.0)
        if args.kind == "mikado":
            spec = mikado(**_mikado_options(args), shear=shear)
        else:
            spec = triangular_lattice(
                spacing=args.spacing,
                rows=args.rows,
                cols=args.cols,
                element_size=args.element_size,
                material=_material(args),
                shear=shear,
            )
        spec = _finish(args, spec)
    if spec.periodic is not None:
        scene = _periodic_scene(spec, run)
    elif spec.bath is not None:
        scene = paper_scene(spec, **run)
        nonaff = ObservableSpec(name="nonaffinity")
        scene = scene.model_copy(update={"observe": [*scene.observe, nonaff]})
    else:
        scene = Scene(model=spec, observe=["shear_force", "shear_stress", "nonaffinity"])
    stats = network_stats(spec)
    if stats.n_elements > LARGE_NETWORK:
        _warn(
            f"the generated network has {stats.n_elements} elements and "
            f"{len(spec.crosslinks)} crosslinks (more than {LARGE_NETWORK}): its runs cost in "
            "proportion, and a long filament wraps a small periodic cell many times; check "
            "--box, --length and --filaments (writing it anyway)"
        )
    pilot = _pilot(scene)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_header(scene, args, pilot) + scene.to_yaml())
    if not args.quiet:
        print(stats)
        print(f"scene: {out}")
    return 0


def _mikado_options(args) -> dict:
    """The :func:`femld.networks.mikado` arguments the command line gives, box or cell."""
    return {
        "n_filaments": args.filaments,
        "length": args.length,
        "box": tuple(args.box),
        "seed": args.seed,
        "polydispersity": args.polydispersity,
        "element_size": args.element_size,
        "material": _material(args),
        "prune": not args.no_prune,
    }


def _periodic_spec(args):
    """The periodic network of ``femld network mikado|lattice --periodic``."""
    from ..networks.lattice import periodic_triangular_lattice
    from ..networks.mikado import mikado

    if args.kind == "mikado":
        try:
            spec = mikado(
                **_mikado_options(args), keep_dangling=not args.prune_dangling, periodic=True
            )
        except ValueError as e:
            raise SceneError(f"femld network mikado --periodic: {e}") from None
    else:
        if args.element_size is not None:
            raise SceneError(
                "--element-size: the periodic lattice has one element per bond (exact for "
                "static shear); drop --element-size"
            )
        try:
            spec = periodic_triangular_lattice(
                args.spacing, args.cols, args.rows, material=_material(args)
            )
        except ValueError as e:
            raise SceneError(f"femld network lattice --periodic: {e}") from None
    return _finish(args, spec)


def _periodic_scene(spec, run: dict) -> Scene:
    """The scene of a periodic network: the run of ``paper_scene`` with a bath, observing the
    Lees--Edwards shear stress and the energy (the plate observables need ``model.shear``)."""
    from ..networks.paper import paper_scene
    from ..scene import ObservableSpec

    observe = [ObservableSpec(name="stress_xy"), ObservableSpec(name="energy")]
    if spec.bath is None:
        return Scene(model=spec, observe=observe)
    scene = paper_scene(spec, **run)
    # the zero-variance estimate where paper_scene gives one (an exact sampler)
    if any(o.estimator == "zero-variance" for o in scene.observe):
        observe.append(ObservableSpec(name="stress_xy", estimator="zero-variance"))
    return scene.model_copy(update={"observe": observe})


def add_network_commands(sub) -> None:
    text = "generate a network scene: mikado (random), lattice (triangular) or paper (Fig. 5)"
    n = sub.add_parser(
        "network",
        help=text,
        description=text + "; writes the scene YAML (--periodic: a Lees-Edwards cell)",
    )
    n.add_argument(
        "kind",
        choices=["mikado", "lattice", "paper"],
        help="mikado: random straight filaments; lattice: triangular; paper: the Fig. 5 network",
    )
    n.add_argument("-o", "--out", required=True, help="scene YAML to write")
    n.add_argument("--seed", type=int, default=3, help="random seed (mikado, paper)")
    n.add_argument("--filaments", type=int, default=20, help="filament count (mikado)")
    n.add_argument("--length", type=float, default=2.5, help="filament length (mikado)")
    n.add_argument(
        "--box",
        type=float,
        nargs=2,
        default=[3.0, 3.0],
        metavar=("W", "H"),
        help="box (or periodic cell) width and height (mikado, lattice)",
    )
    n.add_argument("--polydispersity", type=float, default=0.0, help="relative std of lengths")
    n.add_argument("--no-prune", action="store_true", help="keep dangling ends and clusters")
    n.add_argument(
        "--periodic",
        action="store_true",
        help="periodic (Lees-Edwards) cell of size --box instead of the sheared box "
        "(mikado, lattice)",
    )
    n.add_argument(
        "--prune-dangling",
        action="store_true",
        help="periodic mikado: also remove the ends beyond each filament's last crosslink",
    )
    n.add_argument("--rows", type=int, default=4, help="lattice rows")
    n.add_argument("--cols", type=int, default=4, help="lattice columns")
    n.add_argument("--spacing", type=float, default=1.0, help="lattice spacing")
    n.add_argument("--element-size", type=float, default=None, help="largest element length")
    n.add_argument("--EI", type=float, default=100.0, help="bending rigidity (kT L)")
    n.add_argument("--EA", type=float, default=1e6, help="stretching rigidity (kT / L)")
    n.add_argument(
        "--frame",
        choices=["fixed", "corotational"],
        default="corotational",
        help="element frame: fixed (small rotations) or corotational (large rotations)",
    )
    n.add_argument("--kT", type=float, default=None, help="add a thermal bath (xi = 1)")
    n.add_argument("--gamma", type=float, default=None, help="shear strain of the scene")
    n.add_argument(
        "--material", default="ATP-120nm", help="paper: ATP-120nm, ATP-1.2um or ADP-120nm"
    )
    n.add_argument("--tstar", type=float, default=8.0, help="thermal run length t* (with a bath)")
    n.add_argument("--steps", type=int, default=400, help="time steps of the thermal run")
    n.add_argument("--ensemble", type=int, default=4, help="ensemble members of the thermal run")
    n.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    n.set_defaults(fn=cmd_network)

    text = "strain sweep of a network scene under simple shear: gamma, tau, sem, Afn"
    s = sub.add_parser(
        "shear",
        help=text,
        description=text + "; writes DIR/shear.csv and DIR/shear.json",
    )
    s.add_argument("scene", help="network scene YAML with model.shear (femld network)")
    s.add_argument(
        "--strains", required=True, help="list a,b,c or log range lo:hi:n (e.g. 1e-4:0.5:15)"
    )
    s.add_argument("--out", required=True, help="output directory (shear.csv, shear.json)")
    s.add_argument("--athermal-only", action="store_true", help="zero temperature only")
    s.add_argument("--no-athermal", action="store_true", help="skip the zero-temperature column")
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted sweep in DIR (its finished levels are kept as written)",
    )
    s.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    s.set_defaults(fn=cmd_shear)
