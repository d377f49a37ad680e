"""Run a sweep: pure tasks, per-point results written as they finish, one tidy table.

:func:`run_task` is the unit of work: a point's scene (plain data), its seed and a group of
replicas in, per-member time averages out.  It touches no file and no global state, so any
backend may run it anywhere, again and again, with the same result.

:func:`run_sweep` plans the tasks (:func:`femld.sweep.spec.plan_tasks`), skips what an earlier
run of the same sweep already finished (``resume=True``), hands the rest to a backend and, as
each task comes back, writes

* ``DIR/tasks/<index>.<first>-<last>.json`` when a point is split over several tasks (removed
  once the point is complete);
* ``DIR/points/<index>.json``: the point's summary (observables' mean and sem over all members,
  the members' time averages, replicas, steps, wall time, its scene) as soon as its last task is
  in;

every file atomically (written aside, then renamed), so an interrupted sweep loses at most the
tasks that were running.  At the end the table ``DIR/results.parquet`` and ``DIR/results.csv``
(one row per point) is built from the point files.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import SceneError
from ..threads import ENV
from .backends import Backend, make_backend
from .spec import Point, Sweep, TaskPlan, load_spec, plan_tasks

__all__ = [
    "ReplicaStreams",
    "SweepOutcome",
    "combine",
    "read_points",
    "run_sweep",
    "run_task",
    "sweep",
    "table_rows",
    "write_table",
]


# -- the task --------------------------------------------------------------------------------------
class _Unfoldable(RuntimeError):
    """The integrator asked the folded random stream for something it cannot split."""


class ReplicaStreams:
    """A stand-in for ``numpy.random.Generator`` over ``len(gens)`` folded replicas.

    The state array holds ``width`` members per replica, replica after replica, along its leading
    axis.  A draw whose ensemble axis (second to last, or the only one) has ``len(gens) * width``
    entries is made block by block, each replica's block from that replica's own generator, so
    every replica sees exactly the numbers it would see running alone.  Anything else (another
    method, an ambiguous shape) raises ``_Unfoldable`` and :func:`run_task` runs the replicas
    one by one instead: same numbers, only slower.
    """

    def __init__(self, gens: list[np.random.Generator], width: int):
        self._gens = gens
        self._width = width
        self._B = len(gens) * width

    def standard_normal(self, size=None, dtype=np.float64, out=None):
        if out is not None or size is None:
            raise _Unfoldable("standard_normal without a size (or with out=)")
        size = (int(size),) if np.isscalar(size) else tuple(int(s) for s in size)
        w = self._width
        if len(size) >= 2 and size[-2] == self._B and size[:-2].count(self._B) == 0:
            sub = size[:-2] + (w, size[-1])
            return np.concatenate([g.standard_normal(sub, dtype) for g in self._gens], axis=-2)
        if len(size) == 1 and size[0] == self._B:
            return np.concatenate([g.standard_normal(w, dtype) for g in self._gens])
        raise _Unfoldable(f"standard_normal of shape {size} has no ensemble axis of {self._B}")

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        raise _Unfoldable(f"the integrator uses rng.{name}, which folded replicas do not provide")


def _start_q(scene, model, seqs, width: int) -> np.ndarray | None:
    """The members' start, as the Simulation of ``femld run`` starts (``run.start``): None for
    :meth:`Model.initial_q`, else an equilibrium draw of ``width`` members per replica from a
    stream of that replica's own (so the draw does not depend on how replicas are folded)."""
    from ..start import default_start, equilibrium_start

    if default_start(model, scene.run) != "equilibrium":
        return None
    draws = []
    for ss in seqs:
        start_seq = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, 2**32 - 1))
        draws.append(
            equilibrium_start(model, width, np.random.Generator(np.random.PCG64(start_seq)))
        )
    return np.concatenate(draws)


def _simulate(scene, model, integ, seqs, width):
    from ..api import build_simulation
    from ..start import default_start

    gens = [np.random.Generator(np.random.PCG64(s)) for s in seqs]
    B = len(gens) * width
    run = scene.run.model_copy(update={"ensemble": B})
    q0 = _start_q(scene, model, seqs, width)
    sim = build_simulation(
        scene,
        model,
        integrator=integ,
        run=run,
        start=q0,
        start_label=default_start(model, scene.run),  # the scene's own, drawn per replica
        rng=gens[0] if len(gens) == 1 else ReplicaStreams(gens, width),
    )
    return sim.run()


def _member_averages(res, burn_in: float) -> tuple[dict, dict, dict]:
    from ..simulation import summarize

    use = np.asarray(res.times) >= burn_in
    members, n_samples, batch_sem = {}, {}, {}
    summ = summarize(res.times, res.samples, burn_in)
    for key, s in res.samples.items():
        s = np.asarray(s)[use]
        n_samples[key] = int(s.shape[0])
        members[key] = [float(v) for v in s.mean(axis=0)] if s.shape[0] else []
        batch_sem[key] = summ[key]["sem"]
    return members, n_samples, batch_sem


def _payload(p: Point, t: TaskPlan) -> dict[str, Any]:
    """What a worker needs for task ``t`` of point ``p`` (:func:`run_task`)."""
    return {
        "scene": p.scene,
        "seed": p.seed,
        "replicas": p.replicas,
        "first": t.first,
        "count": t.count,
        "index": p.index,
        # the one thread policy travels with the task: a Dask worker on another machine does
        # not see this process's environment (femld.threads)
        "threads": os.environ.get(ENV, "").strip() or None,
    }


@contextmanager
def _thread_setting(threads: str | None):
    """``FEMLD_THREADS`` set to the sweep's ``threads`` for the task (restored after)."""
    if threads is None:
        yield
        return
    old = os.environ.get(ENV)
    os.environ[ENV] = str(threads)
    try:
        yield
    finally:
        if old is None:
            del os.environ[ENV]
        else:
            os.environ[ENV] = old


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run replicas ``first .. first + count - 1`` of one point; pure (same input, same output).

    ``task`` holds ``scene`` (scene mapping), ``seed`` (the point seed), ``replicas`` (the
    point's total), ``first``, ``count`` and ``index``.  Replica ``r`` draws from
    ``SeedSequence(seed).spawn(replicas)[r]``.  Returns the members' time averages of every
    observable (replica-major), sample counts, steps and wall time.  A run that goes non-finite
    returns ``error``, a scene that cannot be built returns ``fatal`` (both instead of raising:
    they would fail the same way on any retry).
    """
    from ..api import build_integrator
    from ..scene import Scene
    from ..simulation import NonFiniteError

    t0 = time.perf_counter()
    try:
        scene = Scene.model_validate(task["scene"])
        model = scene.compile()
        integ = build_integrator(model, scene.integrator, scene.solver)
    except (SceneError, ValueError) as e:
        return {"index": task["index"], "first": task["first"], "fatal": str(e)}
    first, count, width = int(task["first"]), int(task["count"]), int(scene.run.ensemble)
    seqs = np.random.SeedSequence(int(task["seed"])).spawn(int(task["replicas"]))
    seqs = seqs[first : first + count]

    out: dict[str, Any] = {
        "index": task["index"],
        "first": first,
        "count": count,
        "n_elements": int(model.n_elements),
        "error": None,
    }
    try:
        with _thread_setting(task.get("threads")):
            try:
                results = [_simulate(scene, model, integ, seqs, width)]
            except _Unfoldable:
                results = [_simulate(scene, model, integ, [s], width) for s in seqs]
    except NonFiniteError as e:
        out.update(members={}, n_samples={}, batch_sem={}, steps=int(e.result.summary["steps"]))
        out.update(error=str(e), wall_s=time.perf_counter() - t0)
        return out
    members: dict[str, list[float]] = {}
    for res in results:
        m, n_samples, batch_sem = _member_averages(res, scene.run.burn_in)
        for k, v in m.items():
            members.setdefault(k, []).extend(v)
    out.update(
        members=members,
        n_samples=n_samples,
        batch_sem=batch_sem if len(results) == 1 else {},
        steps=int(results[0].summary["steps"]),
        wall_s=time.perf_counter() - t0,
    )
    return out


def combine(point: Point, parts: list[dict[str, Any]], layout: str = "auto") -> dict[str, Any]:
    """A point's summary from its task results (in any order)."""
    parts = sorted(parts, key=lambda p: p["first"])
    errors = [p["error"] for p in parts if p.get("error")]
    obs: dict[str, Any] = {}
    member_means: dict[str, list[float]] = {}
    if not errors:
        keys = list(parts[0]["members"])
        for k in keys:
            m = np.asarray([v for p in parts for v in p["members"][k]], dtype=float)
            member_means[k] = [float(v) for v in m]
            B = len(m)
            n_samp = int(parts[0]["n_samples"][k])
            if B == 0 or n_samp == 0:
                obs[k] = {"mean": None, "sem": None, "n_samples": 0, "n_members": B}
                continue
            if B >= 2:
                sem, method = float(m.std(ddof=1) / np.sqrt(B)), "members' time averages"
            else:
                sem, method = parts[0]["batch_sem"].get(k), "batch means (10 time blocks)"
            obs[k] = {
                "mean": float(m.mean()),
                "sem": sem,
                "n_samples": n_samp,
                "n_members": B,
                "sem_method": method,
            }
    return {
        "index": point.index,
        "values": point.values,
        "observables": obs,
        "replicas": point.replicas,
        "ensemble": point.ensemble,
        "members": point.replicas * point.ensemble,
        "seed": point.seed,
        "steps": max(int(p["steps"]) for p in parts),
        "wall_s": float(sum(p["wall_s"] for p in parts)),
        "tasks": len(parts),
        "layout": layout,
        "replica_groups": [[int(p["first"]), int(p["count"])] for p in parts],
        "n_elements": parts[0]["n_elements"],
        "error": "; ".join(errors) if errors else None,
        "member_means": member_means,
        "fingerprint": point.fingerprint,
        "femld_version": __version__,
        "scene": point.scene,
    }


def _describe(point: Point) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in point.values.items()) or "base scene"


#: preflight builds distinct models/integrators of at most this many elements (larger ones are
#: left to the tasks, which report a scene that cannot be built as ``fatal``)
PREFLIGHT_MAX_ELEMENTS = 500
PREFLIGHT_MAX_MODELS = 64


def _preflight(points: list[Point]) -> None:
    """Compile the models and build the integrators of the points before any task runs.

    Catches what pydantic cannot (an unconstrained rigid-body mode, ``dt`` above the stability
    limit, unknown integrator options) with the point named, instead of failing on a worker.
    Only models of at most :data:`PREFLIGHT_MAX_ELEMENTS` elements, and at most
    :data:`PREFLIGHT_MAX_MODELS` distinct (model, integrator) pairs.
    """
    from ..api import build_integrator
    from ..scene import Scene

    seen: set[str] = set()
    for p in points:
        key = json.dumps([p.scene["model"], p.scene.get("integrator")], sort_keys=True)
        if key in seen or p.n_elements > PREFLIGHT_MAX_ELEMENTS:
            continue
        if len(seen) >= PREFLIGHT_MAX_MODELS:
            break
        seen.add(key)
        try:
            scene = Scene.model_validate(p.scene)
            build_integrator(scene.compile(), scene.integrator, scene.solver)
        except (SceneError, ValueError) as e:
            raise SceneError(f"sweep point {p.index} ({_describe(p)}): {e}") from None


# -- files -----------------------------------------------------------------------------------------
def _atomic_write(path: Path, text: str | bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    mode = "wb" if isinstance(text, bytes) else "w"
    with open(tmp, mode) as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _dump(obj) -> str:
    return json.dumps(obj, indent=1, allow_nan=True) + "\n"


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_points(out: str | Path, sweep_: Sweep) -> dict[int, dict]:
    """Finished point files in ``out`` that belong to ``sweep_`` (fingerprints match)."""
    got = {}
    for p in sweep_.points:
        d = _read_json(Path(out) / "points" / f"{p.index}.json")
        if d is not None and d.get("fingerprint") == p.fingerprint:
            got[p.index] = d
    return got


# -- the table -------------------------------------------------------------------------------------
def table_rows(sweep_: Sweep, summaries: dict[int, dict]) -> list[dict[str, Any]]:
    """One row per point: index, varied values, ``<obs>_mean``/``<obs>_sem``, replicas, ..."""
    keys: list[str] = []
    for i in sorted(summaries):
        for k in summaries[i]["observables"]:
            if k not in keys:
                keys.append(k)
    any_error = any(s.get("error") for s in summaries.values())
    rows = []
    for i in sorted(summaries):
        s = summaries[i]
        row: dict[str, Any] = {"index": i}
        row.update({p: s["values"].get(p) for p in sweep_.paths})
        for k in keys:
            o = s["observables"].get(k) or {}
            row[f"{k}_mean"] = math.nan if o.get("mean") is None else o["mean"]
            row[f"{k}_sem"] = math.nan if o.get("sem") is None else o["sem"]
        row.update(
            replicas=s["replicas"],
            members=s["members"],
            seed=s["seed"],
            steps=s["steps"],
            wall_s=s["wall_s"],
        )
        if any_error:
            row["error"] = s.get("error") or ""
        rows.append(row)
    return rows


def _csv_cell(v):
    if isinstance(v, list | dict):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return v


def write_table(out: Path, rows: list[dict[str, Any]]) -> list[Path]:
    """``results.csv`` always, ``results.parquet`` when pyarrow is installed."""
    import csv
    import io

    written = []
    cols = list(rows[0]) if rows else ["index"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _csv_cell(r.get(c)) for c in cols})
    _atomic_write(out / "results.csv", buf.getvalue())
    written.append(out / "results.csv")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        import warnings

        warnings.warn(
            "pyarrow is not installed: wrote results.csv only (pip install 'femld[sweep]')",
            stacklevel=3,
        )
        return written
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        try:
            arrays[c] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays[c] = pa.array([json.dumps(v) for v in vals])
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(arrays), sink)
    _atomic_write(out / "results.parquet", sink.getvalue().to_pybytes())
    written.append(out / "results.parquet")
    return written


# -- progress --------------------------------------------------------------------------------------
class _Progress:
    """One line on stderr: points done, tasks per second, element-steps per second, ETA."""

    def __init__(self, n_points: int, n_tasks: int, enabled: bool, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.n_points, self.n_tasks = max(n_points, 1), n_tasks
        self.points = self.tasks = 0
        self.task_wall = 0.0
        self.work = 0.0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, points_done: int, task: dict | None = None) -> None:
        self.points = points_done
        if task is not None:
            self.tasks += 1
            self.task_wall += task["wall_s"]
            members = sum(len(v) for v in list(task["members"].values())[:1])
            self.work += task["steps"] * task["n_elements"] * members
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and points_done < self.n_points:
            return
        self._last = now
        el = now - self.t0
        frac = self.tasks / self.n_tasks if self.n_tasks else 1.0
        eta = el / frac - el if frac > 0 else float("nan")
        bar = "#" * int(24 * points_done / self.n_points)
        per = self.task_wall / self.tasks if self.tasks else float("nan")
        rate = self.work / self.task_wall if self.task_wall > 0 else float("nan")

        def f(x, spec):
            return format(x, spec) if math.isfinite(x) else "--".rjust(len(format(1.0, spec)))

        self.stream.write(
            f"\r[{bar:<24}] {points_done}/{self.n_points} points  {f(per, '6.2f')} s/task  "
            f"{f(rate, '8.3g')} el-steps/s/task  ETA {f(eta, '6.1f')} s "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# -- the sweep -------------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did: the table rows and which points it computed or reused."""

    sweep: Sweep
    rows: list[dict[str, Any]]
    summaries: dict[int, dict]
    computed: list[int] = field(default_factory=list)
    reused: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)
    tasks_run: int = 0
    wall_s: float = 0.0
    backend: str = ""
    files: list[Path] = field(default_factory=list)


def run_sweep(
    spec_or_path,
    out: str | Path | None = None,
    backend=None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    local_cluster: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    base_dir: str | Path | None = None,
    on_point=None,
) -> SweepOutcome:
    """Run a sweep and return a :class:`SweepOutcome` (see :func:`sweep` for the arguments).

    ``on_point(summary)`` is called after each point file is written (tests use it to
    interrupt a sweep).
    """
    t0 = time.perf_counter()
    sw = spec_or_path if isinstance(spec_or_path, Sweep) else load_spec(spec_or_path, base_dir)
    layout = sw.spec.layout
    outdir = Path(out) if out is not None else None
    if resume and outdir is None:
        raise SceneError("resume needs an output directory (--out DIR)")
    summaries: dict[int, dict] = {}
    reused: list[int] = []
    done_tasks: dict[str, dict] = {}
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
        _atomic_write(outdir / "sweep.json", _dump(sw.to_dict()))
        if resume:
            summaries = read_points(outdir, sw)
            reused = sorted(summaries)
    plans: dict[int, list[TaskPlan]] = {}
    payloads = []
    for p in sw.points:
        if p.index in summaries:
            continue
        plans[p.index] = plan_tasks(p, layout)
        for t in plans[p.index]:
            if resume and len(plans[p.index]) > 1:
                d = _read_json(outdir / "tasks" / f"{t.key}.json")
                if d is not None and d.get("fingerprint") == p.fingerprint:
                    done_tasks[t.key] = d
                    continue
            payloads.append((t.key, _payload(p, t)))
    by_index = {p.index: p for p in sw.points}
    parts: dict[int, dict[str, dict]] = {i: {} for i in plans}
    for key, d in done_tasks.items():
        parts[int(key.split(".")[0])][key] = d
    computed: list[int] = []

    def finish(i: int) -> None:
        point = by_index[i]
        s = combine(point, list(parts.pop(i).values()), layout)
        if outdir is not None:
            _atomic_write(outdir / "points" / f"{i}.json", _dump(s))
            for t in plans[i]:
                if len(plans[i]) > 1:
                    (outdir / "tasks" / f"{t.key}.json").unlink(missing_ok=True)
        summaries[i] = s
        computed.append(i)
        if on_point is not None:
            on_point(s)

    _preflight([by_index[i] for i in plans])
    be, owned = None, False
    if payloads:  # nothing to run: start no pool or cluster
        be, owned = make_backend(
            backend, workers=workers, scheduler=scheduler, local_cluster=local_cluster
        )
    n_run = 0
    show = (sys.stderr.isatty() if progress is None else bool(progress)) and bool(payloads)
    bar = _Progress(len(sw.points), len(payloads), show)
    try:
        bar.update(len(summaries))
        # points whose tasks were all found on disk
        for i in [i for i in plans if len(parts[i]) == len(plans[i])]:
            finish(i)
        if payloads:
            for key, res in be.run(run_task, payloads):
                n_run += 1
                i = int(res["index"])
                if res.get("fatal"):
                    raise SceneError(f"sweep point {i} ({_describe(by_index[i])}): {res['fatal']}")
                parts[i][key] = res
                if outdir is not None and len(plans[i]) > 1 and len(parts[i]) < len(plans[i]):
                    _atomic_write(
                        outdir / "tasks" / f"{key}.json",
                        _dump({**res, "fingerprint": by_index[i].fingerprint}),
                    )
                if len(parts[i]) == len(plans[i]):
                    finish(i)
                bar.update(len(summaries), res)
    finally:
        bar.close()
        if owned and be is not None:
            be.close()
    rows = table_rows(sw, summaries)
    files = write_table(outdir, rows) if outdir is not None else []
    return SweepOutcome(
        sweep=sw,
        rows=rows,
        summaries=summaries,
        computed=sorted(computed),
        reused=reused,
        failed=sorted(i for i, s in summaries.items() if s.get("error")),
        tasks_run=n_run,
        wall_s=time.perf_counter() - t0,
        backend=be.describe() if isinstance(be, Backend) else "no backend (nothing to run)",
        files=files,
    )


def sweep(
    spec_or_path,
    out: str | Path | None = None,
    backend=None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    local_cluster: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    as_frame: bool | None = None,
    base_dir: str | Path | None = None,
):
    """Run a parameter sweep; one row per point.

    Parameters
    ----------
    spec_or_path : path, YAML text, mapping or SweepSpec
        The sweep (see :mod:`femld.sweep.spec`).
    out : path, optional
        Output directory: ``points/<index>.json``, ``results.parquet``, ``results.csv``.  None:
        nothing is written.
    backend : optional
        ``None``/``"auto"``, ``"in-process"``, ``"pool"``, ``"dask"``, ``"local-cluster"``, a
        scheduler address ``tcp://HOST:PORT``, a ``distributed.Client`` or a
        :class:`~femld.sweep.backends.Backend` (see :func:`~femld.sweep.backends.make_backend`).
    workers, scheduler, local_cluster :
        What ``--workers N``, ``--scheduler ADDR`` and ``--local-cluster N`` select.
    resume : bool
        Keep the points (and tasks) already finished in ``out`` by this same sweep.
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    as_frame : bool, optional
        Return a pandas DataFrame (default: when pandas is installed) instead of a list of
        dicts.

    Returns
    -------
    list of dict or pandas.DataFrame
        Columns: ``index``, the varied paths, ``<obs>_mean``, ``<obs>_sem`` for each observable,
        ``replicas``, ``members``, ``seed``, ``steps``, ``wall_s`` (and ``error`` when a point's
        run went non-finite).
    """
    res = run_sweep(
        spec_or_path,
        out,
        backend,
        workers=workers,
        scheduler=scheduler,
        local_cluster=local_cluster,
        resume=resume,
        progress=progress,
        base_dir=base_dir,
    )
    if as_frame is None or as_frame:
        try:
            import pandas as pd
        except ImportError:
            if as_frame:
                raise ImportError("as_frame=True needs pandas (pip install pandas)") from None
            return res.rows
        return pd.DataFrame(res.rows)
    return res.rows
