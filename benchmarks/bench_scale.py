"""How femld sweeps scale: workers, memory per element, and a cluster-size projection.

1. **Sweep scaling.**  A sweep of 64 tiny points (one hinged 2D filament, 4 elements, 2 members,
   one task per point) on a Dask ``LocalCluster`` of 1 and 2 worker processes, plus the
   in-process and process-pool backends for reference: wall time, speed-up, and overhead per
   task ``(wall x workers - sum of task compute times) / tasks``.  Two task sizes: 200 steps
   (overhead-dominated) and ``--steps`` steps.  Every backend must give identical results.
2. **Largest single-process model.**  3D filaments of growing size (``beam3d``, linear path,
   ``implicit`` integrator, sparse LU) are compiled, their integrator built and stepped in a
   fresh subprocess each; the peak resident memory above the import baseline
   (``resource.getrusage``) gives bytes per element and, against ``MemAvailable``, the largest
   model one process can hold.  Measured twice: as femld compiles today, and with the rigid-body
   check's dense full SVD replaced by a thin one (``--no-thin`` skips that; see the note
   printed).
3. **Projection** of a 1e6-element 3D network study on a 100-node cluster from the measured
   cost per element-step (assumptions printed with the result, all adjustable by options).

Usage::

    python benchmarks/bench_scale.py [--points 64] [--steps 20000] [--json out.json]
                                     [--skip-sweep] [--skip-memory]

The default run takes about 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

# -- 1. sweep scaling ----------------------------------------------------------------------------


def tiny_spec(points: int, steps: int) -> dict:
    dt = 1e-8
    scene = {
        "model": {
            "dimension": 2,
            "element": "beam2d",
            "bath": {"kT": 1.0, "xi": 1.0, "noise": "element"},
            "filaments": [
                {
                    "id": "f1",
                    "points": [[0.0, 0.0], [1.0, 0.0]],
                    "n_elements": 4,
                    "material": {"EI": 100.0},
                }
            ],
            "supports": [
                {"type": "hinge", "filament": "f1", "at": "start"},
                {"type": "hinge", "filament": "f1", "at": "end"},
            ],
        },
        "integrator": {"type": "euler-maruyama", "dt": dt},
        "run": {"t_end": steps * dt, "sample_every": 10, "ensemble": 2, "seed": 1},
        "observe": ["midpoint_w2"],
    }
    return {"scene": scene, "vary": {"run.seed": list(range(1, points + 1))}, "replicas": 1}


def _stats(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def bench_sweep(points: int, steps_list: list[int]) -> list[dict]:
    from femld.sweep import DaskBackend, InProcess, ProcessPool, run_sweep

    out = []
    t = time.perf_counter()
    clusters = {}
    for n in (1, 2):
        t = time.perf_counter()
        clusters[n] = DaskBackend(local_workers=n)
        clusters[n].startup_s = time.perf_counter() - t
    try:
        for steps in steps_list:
            spec = tiny_spec(points, steps)
            ref = None
            backends = [
                ("in-process", InProcess(), 1, 0.0),
                ("process pool", ProcessPool(2), 2, 0.0),
                ("LocalCluster", clusters[1], 1, clusters[1].startup_s),
                ("LocalCluster", clusters[2], 2, clusters[2].startup_s),
            ]
            for name, be, workers, startup in backends:
                res = run_sweep(spec, backend=be, progress=False)
                compute = sum(s["wall_s"] for s in res.summaries.values())
                row = {
                    "steps": steps,
                    "backend": name,
                    "workers": workers,
                    "wall_s": res.wall_s,
                    "startup_s": startup,
                    "task_compute_s": compute / points,
                    "overhead_per_task_s": (res.wall_s * workers - compute) / points,
                }
                if ref is None:
                    ref = res
                elif _stats(res.rows) != _stats(ref.rows):
                    raise AssertionError(f"{name} ({workers}) gave different results")
                out.append(row)
    finally:
        for c in clusters.values():
            c.close()
    for steps in steps_list:
        base = next(
            r
            for r in out
            if r["steps"] == steps and r["backend"] == "LocalCluster" and r["workers"] == 1
        )
        for r in out:
            if r["steps"] == steps:
                r["speedup_vs_1_worker"] = base["wall_s"] / r["wall_s"]
    return out


def print_sweep(rows: list[dict], points: int, load: tuple[float, float]) -> None:
    print(f"\n1. sweep of {points} tiny points (2D, 4 elements, 2 members, one task per point)")
    print(
        f"   {os.cpu_count()} cores, load average {load[0]:.2f} before and {load[1]:.2f} after "
        "(other jobs count: a busy core caps the 2-worker speed-up)"
    )
    print(
        f"{'steps':>7} {'backend':<14} {'workers':>7} {'wall s':>8} {'speed-up':>9} "
        f"{'compute/task':>13} {'overhead/task':>14} {'startup s':>10}"
    )
    for r in rows:
        print(
            f"{r['steps']:>7} {r['backend']:<14} {r['workers']:>7} {r['wall_s']:>8.2f} "
            f"{r['speedup_vs_1_worker']:>8.2f}x {1e3 * r['task_compute_s']:>10.2f} ms "
            f"{1e3 * r['overhead_per_task_s']:>11.2f} ms {r['startup_s']:>10.2f}"
        )
    print(
        "   (speed-up relative to the 1-worker LocalCluster; the process pool's wall time includes "
        "starting its workers;\n   results identical on all backends)"
    )
    big = max(r["steps"] for r in rows)
    lc = {r["workers"]: r for r in rows if r["steps"] == big and r["backend"] == "LocalCluster"}
    c, o = lc[1]["task_compute_s"], lc[1]["overhead_per_task_s"]
    print(
        f"   on 2 idle cores the measured 1-worker compute ({1e3 * c:.0f} ms) and overhead "
        f"({1e3 * o:.1f} ms) per task (overhead counted as serial) would give a 2-worker "
        f"speed-up of {(c + o) / (c / 2 + o):.2f}x"
    )


# -- 2. memory per element -----------------------------------------------------------------------

_THIN = """
import types
import numpy as np
import scipy.linalg as sla
import femld.model as fm

_orig = sla.null_space


def _thin_null_space(A, rcond=None, **kw):
    A = np.asarray(A)
    if A.shape[0] < A.shape[1]:
        return _orig(A, rcond=rcond, **kw)
    _, s, vh = np.linalg.svd(A, full_matrices=False)
    rc = np.finfo(float).eps * max(A.shape) if rcond is None else rcond
    num = int(np.sum(s > np.amax(s, initial=0.0) * rc))
    return vh[num:, :].T.conj()


fm.sla = types.SimpleNamespace(**{k: getattr(sla, k) for k in dir(sla) if not k.startswith("_")})
fm.sla.null_space = _thin_null_space
"""


def probe(n: int, ensemble: int, integrator: str, extensible: bool, thin: bool, step_s: float):
    """Build and step one 3D model in this process; print one JSON line."""
    import resource

    import numpy as np

    import femld
    from femld.api import build_integrator
    from femld.integrators.base import State

    if thin:
        exec(_THIN, {})
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    mat = {"EI": 100.0, **({"EA": 1e6} if extensible else {})}
    d = {
        "model": {
            "dimension": 3,
            "element": "beam3d",
            "bath": {"kT": 1.0, "xi": 1.0, "noise": "element"},
            "filaments": [
                {
                    "id": "f",
                    "points": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
                    "n_elements": n,
                    "material": mat,
                }
            ],
            "supports": [
                {"type": "clamp", "filament": "f", "at": "start"},
                {"type": "hinge", "filament": "f", "at": "end"},
            ],
        },
        "integrator": {"type": integrator, "dt": 1e-7},
        "run": {"t_end": 1.0, "ensemble": ensemble},
    }
    sc = femld.Scene.model_validate(d)
    t0 = time.perf_counter()
    model = sc.compile()
    t1 = time.perf_counter()
    integ = build_integrator(model, sc.integrator)
    t2 = time.perf_counter()
    st = integ.advance(State.initial(model, ensemble, 1), 1)
    k, t = 0, time.perf_counter()
    while time.perf_counter() - t < step_s or k == 0:
        st = integ.advance(st, 1)
        k += 1
    per_step = (time.perf_counter() - t) / k
    assert np.all(np.isfinite(st.q))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(
        json.dumps(
            {
                "n": n,
                "ensemble": ensemble,
                "integrator": integrator,
                "extensible": extensible,
                "thin": thin,
                "n_red": int(model.n_red),
                "compile_s": t1 - t0,
                "build_s": t2 - t1,
                "step_s": per_step,
                "ns_per_element_step": 1e9 * per_step / (n * ensemble),
                "mem_bytes": (peak - base) * 1024,
            }
        )
    )


def run_probe(n, ensemble=1, integrator="implicit", extensible=False, thin=False, step_s=0.5):
    cmd = [sys.executable, __file__, "--probe", str(n), str(ensemble), integrator]
    cmd += ["ea" if extensible else "linear", "thin" if thin else "asis", str(step_s)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"probe {cmd[3:]} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def mem_available() -> int:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def bench_memory(thin: bool) -> dict:
    asis = [run_probe(n) for n in (125, 250, 500, 1000)]
    res = {"asis": asis, "mem_available": mem_available()}
    if thin:
        res["thin"] = [run_probe(n, thin=True) for n in (1000, 10000, 40000)]
        res["thin_B8"] = run_probe(10000, ensemble=8, thin=True)
    res["nonlinear"] = run_probe(300, integrator="implicit", extensible=True, thin=thin)
    return res


def _largest(points: list[dict], avail: float, power: float) -> float:
    """n with mem(n) = avail for mem ~ a + c n^power fitted through the two largest sizes."""
    a, b = points[-2], points[-1]
    c = (b["mem_bytes"] - a["mem_bytes"]) / (b["n"] ** power - a["n"] ** power)
    off = b["mem_bytes"] - c * b["n"] ** power
    return ((avail - off) / c) ** (1 / power) if c > 0 else float("inf")


def print_memory(m: dict) -> dict:
    avail = 0.8 * m["mem_available"]
    print("\n2. memory and cost per element (3D beam3d, linear path, implicit theta = 0.5)")
    print(
        f"{'check':<8} {'elements':>9} {'free DOFs':>10} {'compile s':>10} {'memory MiB':>11} "
        f"{'bytes/el':>9} {'ns/el-step':>11}"
    )
    rows = [("as is", r) for r in m["asis"]] + [("thin", r) for r in m.get("thin", [])]
    for tag, r in rows:
        print(
            f"{tag:<8} {r['n']:>9} {r['n_red']:>10} {r['compile_s']:>10.2f} "
            f"{r['mem_bytes'] / 2**20:>11.1f} {r['mem_bytes'] / r['n']:>9.0f} "
            f"{r['ns_per_element_step']:>11.1f}"
        )
    out = {"avail_bytes": avail}
    out["largest_asis"] = _largest(m["asis"], avail, 2.0)
    print(
        f"   as femld compiles today, memory grows like n^2: Model.free_rigid_modes calls "
        f"scipy.linalg.null_space on a (2 n_full) x 6 matrix, a full SVD whose U is "
        f"(2 n_full)^2 doubles.\n   Largest single-process 3D model in 80 % of MemAvailable "
        f"({avail / 2**30:.1f} GiB): ~{out['largest_asis']:.3g} elements."
    )
    if "thin" in m:
        t = m["thin"]
        slope = (t[-1]["mem_bytes"] - t[-2]["mem_bytes"]) / (t[-1]["n"] - t[-2]["n"])
        out["bytes_per_element"] = slope
        out["largest_thin"] = _largest(t, avail, 1.0)
        out["ns_linear"] = t[-1]["ns_per_element_step"]
        b8 = m["thin_B8"]
        print(
            f"   with a thin SVD in that check (same null space, memory linear in n): "
            f"{slope:.3g} bytes per element, largest model ~{out['largest_thin']:.3g} elements.\n"
            f"   cost: {out['ns_linear']:.0f} ns per element-step at {t[-1]['n']} elements "
            f"(B = 1), {b8['ns_per_element_step']:.0f} ns at {b8['n']} elements x B = 8."
        )
    else:
        out["ns_linear"] = m["asis"][-1]["ns_per_element_step"]
        out["bytes_per_element"] = m["asis"][-1]["mem_bytes"] / m["asis"][-1]["n"]
    nl = m["nonlinear"]
    out["ns_nonlinear"] = nl["ns_per_element_step"]
    print(
        f"   extensible (von Karman) 3D model, implicit, {nl['n']} elements: "
        f"{nl['ns_per_element_step']:.0f} ns per element-step (tangent refactorised every step)"
    )
    return out


# -- 3. projection -------------------------------------------------------------------------------


def project(args, mem: dict, sweep_rows: list[dict] | None) -> dict:
    n_el, steps = args.elements, args.run_steps
    runs = args.study_points * args.study_replicas
    eff = args.efficiency
    overhead = 0.0
    if sweep_rows:
        big = max(r["steps"] for r in sweep_rows)
        lc2 = next(
            r
            for r in sweep_rows
            if r["steps"] == big and r["backend"] == "LocalCluster" and r["workers"] == 2
        )
        overhead = max(0.0, lc2["overhead_per_task_s"])
    task_mem = mem["bytes_per_element"] * n_el
    per_node = max(1, min(args.cores, int(args.node_mem_gib * 2**30 // max(task_mem, 1))))
    slots = args.nodes * per_node
    print(f"\n3. projection: {n_el:.0e}-element 3D network study on {args.nodes} nodes")
    print(
        f"   assumptions: {args.study_points} parameter points x {args.study_replicas} replicas "
        f"= {runs} independent runs of {steps:.0e} steps, one member each; {args.cores} cores "
        f"and {args.node_mem_gib} GiB per node;\n   one run per core (no domain decomposition: "
        f"a run is one process); cost per element-step as measured here for one long filament "
        f"(banded sparse LU),\n   i.e. crosslink fill-in of a real network and cache effects of "
        f"a 1e6-element factor not included (optimistic); memory per element as measured "
        f"({mem['bytes_per_element']:.3g} B);\n   parallel efficiency {eff:.2f} (assumed: "
        f"memory-bandwidth contention between the runs of a node) and {1e3 * overhead:.1f} ms "
        "scheduling overhead per task (measured, negligible)."
    )
    out = {"runs": runs, "slots": slots, "runs_per_node": per_node, "efficiency": eff}
    print(
        f"   memory per run: {task_mem / 2**30:.1f} GiB -> {per_node} concurrent runs per node "
        f"({slots} in all)"
    )
    for label, ns in (("linear", mem["ns_linear"]), ("extensible", mem["ns_nonlinear"])):
        run_s = n_el * steps * ns * 1e-9 + overhead
        waves = -(-runs // slots)
        wall = waves * run_s / eff
        out[label] = {"run_hours": run_s / 3600, "wall_hours": wall / 3600, "waves": waves}
        print(
            f"   {label:<10}: {ns:7.0f} ns/el-step -> {run_s / 3600:8.1f} h per run, {waves} "
            f"wave(s) of {min(runs, slots)} runs -> {wall / 3600:8.1f} h wall "
            f"({runs * run_s / 3600:.3g} core-hours)"
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=64, help="points of the scaling sweep")
    ap.add_argument("--steps", type=int, default=20000, help="steps per point (larger task)")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--no-thin", action="store_true", help="skip the thin-SVD memory probes")
    ap.add_argument("--elements", type=float, default=1e6, help="projection: model size")
    ap.add_argument("--run-steps", type=float, default=1e5, help="projection: steps per run")
    ap.add_argument("--study-points", type=int, default=100)
    ap.add_argument("--study-replicas", type=int, default=8)
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--cores", type=int, default=32, help="cores per node")
    ap.add_argument("--node-mem-gib", type=float, default=256.0)
    ap.add_argument("--efficiency", type=float, default=0.9, help="projection: per-node efficiency")
    ap.add_argument("--json", default=None, help="write all numbers to this file")
    ap.add_argument("--probe", nargs=6, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe:
        n, B, integ, ea, thin, step_s = args.probe
        probe(int(n), int(B), integ, ea == "ea", thin == "thin", float(step_s))
        return
    t0 = time.perf_counter()
    result: dict = {}
    sweep_rows = None
    if not args.skip_sweep:
        l0 = os.getloadavg()[0]
        sweep_rows = bench_sweep(args.points, [200, args.steps])
        print_sweep(sweep_rows, args.points, (l0, os.getloadavg()[0]))
        result["sweep"] = sweep_rows
    if not args.skip_memory:
        m = bench_memory(thin=not args.no_thin)
        result["memory"] = m
        mem = print_memory(m)
        result["memory_summary"] = mem
        result["projection"] = project(args, mem, sweep_rows)
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1, default=float))


if __name__ == "__main__":
    main()
