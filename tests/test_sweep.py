"""Parameter sweeps: spec checks, replica statistics, backends, lost workers, resume, CLI."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from scenes import filament_scene

import femld
from femld.cli.sweep import add_sweep_command, cmd_sweep
from femld.scene import SceneError
from femld.sweep import load_spec, plan_tasks, run_sweep, sweep
from femld.sweep.backends import Backend, InProcess, ProcessPool

ROOT = Path(__file__).resolve().parents[1]
EI = "model.filaments.0.material.EI"


def tiny(**kw):
    return filament_scene(n=4, dt=1e-8, t_end=2e-6, ensemble=2, **kw)


def spec(**kw):
    d = {"scene": tiny(), "vary": {EI: [50.0, 100.0], "run.seed": [1, 2]}, "replicas": 2}
    d.update(kw)
    return d


def test_a_path_in_the_notation_of_the_messages_is_the_same_path():
    """``model.filaments[0].material.EI`` (as femld's error messages write a field) varies the
    same field as ``model.filaments.0.material.EI``."""
    dotted = load_spec(spec(vary={EI: [50.0]}))
    brackets = load_spec(spec(vary={"model.filaments[0].material.EI": [50.0]}))
    assert [p.scene for p in brackets.points] == [p.scene for p in dotted.points]
    assert brackets.points[0].scene["model"]["filaments"][0]["material"]["EI"] == 50.0


def stats(rows):
    """Everything in the rows except the wall time."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def args(path, out, **kw):
    ns = dict(spec=str(path), out=str(out), workers=1, scheduler=None, local_cluster=None)
    ns.update(resume=False, quiet=True)
    ns.update(kw)
    return argparse.Namespace(**ns)


# -- the spec --------------------------------------------------------------------------------------
def test_grid_zip_and_seeds():
    sw = load_spec(spec())
    assert [p.values for p in sw.points] == [
        {EI: 50.0, "run.seed": 1},
        {EI: 50.0, "run.seed": 2},
        {EI: 100.0, "run.seed": 1},
        {EI: 100.0, "run.seed": 2},
    ]
    assert [p.seed for p in sw.points] == [1, 2, 1, 2]
    assert sw.points[2].scene["model"]["filaments"][0]["material"]["EI"] == 100.0
    z = load_spec(spec(zip=True))
    assert [p.values for p in z.points] == [{EI: 50.0, "run.seed": 1}, {EI: 100.0, "run.seed": 2}]
    # list-valued fields by index: the Fig. 4 sweep
    fig4 = load_spec(ROOT / "examples" / "sweep_fig4.yaml")
    assert len(fig4.points) == 11 and fig4.spec.replicas == 8
    assert fig4.points[10].scene["model"]["supports"][1]["displacement"][0] < 0
    assert len({p.seed for p in fig4.points}) == 11


def test_layout_rule_folds_small_points_and_splits_expensive_ones(monkeypatch):
    p = load_spec(spec(replicas=5)).points[0]
    assert [(t.first, t.count) for t in plan_tasks(p)] == [(0, 5)]
    assert [(t.first, t.count) for t in plan_tasks(p, "split")] == [(i, 1) for i in range(5)]
    import femld.sweep.spec as sp

    cost = p.ensemble * p.n_elements * p.n_steps  # one replica's element-steps
    monkeypatch.setattr(sp, "TASK_MAX_COST", 2 * cost)
    assert [(t.first, t.count) for t in plan_tasks(p)] == [(0, 2), (2, 2), (4, 1)]
    monkeypatch.setattr(sp, "FOLD_MAX_WIDTH", 1)
    assert len(plan_tasks(p)) == 5


BAD = [
    ({"vary": {"model.filaments.0.material.EJ": [1.0]}}, "model.filaments.0.material.EJ"),
    ({"vary": {"model.filaments.3.material.EI": [1.0]}}, "index 3 is out of range"),
    ({"vary": {"model.filaments.first.n_elements": [4]}}, "index it with a number"),
    ({"vary": {"model.supports.0.displacement": [[0.0, 0.0]]}}, "no field 'displacement'"),
    ({"vary": {EI: []}}, f"vary '{EI}': the list of values is empty"),
    ({"vary": {EI: 5.0}}, "give a list of values"),
    # the scene's own message names the field as every femld message does: filaments[0]
    ({"vary": {EI: [50.0, "stiff"]}}, "model.filaments[0].material.EI: Input should be a valid"),
    ({"vary": {EI: [-1.0]}}, "model.filaments[0].material.EI: Input should be greater than 0"),
    ({"zip": True, "vary": {EI: [1.0, 2.0], "run.seed": [1]}}, f"{EI} has 2, run.seed has 1"),
    ({"replicas": 0}, "replicas"),
    ({"repeats": 3}, "repeats"),
    ({"scene": "missing.yaml"}, "missing.yaml"),
]


@pytest.mark.parametrize("k", range(len(BAD)))
def test_bad_specs_name_the_path(tmp_path, k):
    change, needle = BAD[k]
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec(**change)))
    with pytest.raises(SceneError) as e:
        cmd_sweep(args(path, tmp_path / "out"))
    assert needle in str(e.value)
    assert not (tmp_path / "out").exists()


def test_bad_spec_exits_2_with_one_line(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec(vary={"run.sead": [1, 2]})))
    p = subprocess.run(
        [sys.executable, "-m", "femld.cli.sweep", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert "vary 'run.sead': run has no field 'sead'" in p.stderr


def test_add_sweep_command_wires_into_a_parser():
    parser = argparse.ArgumentParser(prog="femld")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sweep_command(sub)
    a = parser.parse_args(["sweep", "s.yaml", "--out", "d", "--local-cluster", "2", "--resume"])
    assert a.fn is cmd_sweep and a.local_cluster == 2 and a.resume and a.workers is None
    with pytest.raises(SystemExit):
        parser.parse_args(["sweep", "s.yaml", "--out", "d", "--workers", "2", "--scheduler", "x"])


def test_main_cli_wiring_prints_one_line_and_exits_2(tmp_path, monkeypatch, capsys):
    """`femld sweep` through the main CLI: bad spec -> one line, exit 2; good -> exit 0."""
    import femld.cli as main_cli

    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec(zip=True, vary={EI: [1.0, 2.0, 3.0], "run.seed": [1]})))
    assert main_cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("femld: vary with zip: true needs lists")
    path.write_text(yaml.safe_dump(spec(vary={EI: [50.0]}, replicas=1)))
    assert main_cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    assert (tmp_path / "o" / "results.csv").exists()


# -- statistics ------------------------------------------------------------------------------------
def test_point_combines_all_replica_members_from_spawned_streams():
    """mean and sem over replicas x ensemble members, replica r from SeedSequence.spawn; each
    replica starts as `femld run` does (run.start, here the equilibrium draw), drawn from a
    start stream of the replica's own."""
    from femld.api import build_simulation
    from femld.integrators.base import State
    from femld.start import equilibrium_start

    res = run_sweep(spec(replicas=3, vary={"run.seed": [7]}), workers=1, progress=False)
    (s,) = res.summaries.values()
    scene = femld.Scene.model_validate(tiny(seed=7))
    model = scene.compile()
    members = []
    for ss in np.random.SeedSequence(7).spawn(3):
        sim = build_simulation(scene, model)
        rng = np.random.Generator(np.random.PCG64(ss))
        start = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, 2**32 - 1))
        q0 = equilibrium_start(model, 2, np.random.Generator(np.random.PCG64(start)))
        r = sim.run(State(q=q0, t=0.0, step=0, rng=rng))
        members.extend(r.samples["midpoint_w2"].mean(axis=0))
    m = np.asarray(members)
    o = s["observables"]["midpoint_w2"]
    assert o["n_members"] == 6 and s["members"] == 6 and s["tasks"] == 1
    assert o["mean"] == pytest.approx(m.mean(), rel=1e-12)
    assert o["sem"] == pytest.approx(m.std(ddof=1) / np.sqrt(6), rel=1e-10)
    assert s["member_means"]["midpoint_w2"] == pytest.approx(members, rel=1e-12)


def test_folded_and_split_replicas_agree():
    rows = {
        lay: sweep(spec(layout=lay), workers=1, progress=False, as_frame=False)
        for lay in ("fold", "split", "auto")
    }
    for a, b in ((rows["fold"], rows["split"]), (rows["fold"], rows["auto"])):
        for ra, rb in zip(a, b, strict=True):
            assert ra["midpoint_w2_mean"] == pytest.approx(rb["midpoint_w2_mean"], rel=1e-12)
            assert ra["midpoint_w2_sem"] == pytest.approx(rb["midpoint_w2_sem"], rel=1e-10)
    # different seeds, different numbers; same seed, other EI: common random numbers
    m = [r["midpoint_w2_mean"] for r in rows["fold"]]
    assert len(set(m)) == 4


# -- backends --------------------------------------------------------------------------------------
def test_process_pool_matches_in_process(tmp_path):
    a = run_sweep(spec(), tmp_path / "a", workers=1, progress=False)
    b = run_sweep(spec(), tmp_path / "b", workers=2, progress=False)
    assert b.backend == "process pool (2 workers)"
    assert stats(a.rows) == stats(b.rows)
    for i in range(4):
        pa, pb = (json.loads((tmp_path / d / "points" / f"{i}.json").read_text()) for d in "ab")
        pa.pop("wall_s"), pb.pop("wall_s")
        assert pa == pb
    # the table: parquet and csv, one row per point
    pq = pytest.importorskip("pyarrow.parquet")
    t = pq.read_table(tmp_path / "a" / "results.parquet").to_pylist()
    assert stats(t) == stats(a.rows)
    assert set(t[0]) >= {EI, "run.seed", "midpoint_w2_mean", "midpoint_w2_sem", "replicas"}
    csv_rows = (tmp_path / "a" / "results.csv").read_text().splitlines()
    assert len(csv_rows) == 5 and csv_rows[0].startswith(f"index,{EI},run.seed,midpoint_w2_mean")


def test_process_pool_survives_a_killed_worker():
    """SIGKILL a pool worker mid-sweep: the pool restarts and re-runs the unfinished tasks."""
    import multiprocessing as mp

    sp = {
        "scene": filament_scene(n=4, dt=1e-8, t_end=3e-4, ensemble=2),
        "vary": {"run.seed": [21, 22, 23, 24]},
    }
    killed = []

    def kill_one(_summary):
        kids = [p for p in mp.active_children() if p.name.startswith("SpawnProcess")]
        if not killed and kids:
            os.kill(kids[0].pid, signal.SIGKILL)
            killed.append(kids[0].pid)

    pool = ProcessPool(2)
    got = run_sweep(sp, backend=pool, progress=False, on_point=kill_one)
    assert killed and pool.restarts == 1 and sorted(got.summaries) == [0, 1, 2, 3]
    assert stats(got.rows) == stats(run_sweep(sp, workers=1, progress=False).rows)


class _Reversed(Backend):
    """Runs the tasks last first."""

    def run(self, fn, tasks):
        for key, payload in reversed(list(tasks)):
            yield key, fn(payload)


def test_results_do_not_depend_on_task_order():
    sp = spec(layout="split")
    fwd = run_sweep(sp, workers=1, progress=False)
    rev = run_sweep(sp, backend=_Reversed(), progress=False)
    assert stats(fwd.rows) == stats(rev.rows) and rev.computed == [0, 1, 2, 3]


@pytest.fixture(scope="module")
def dask_backend():
    pytest.importorskip("distributed")
    from femld.sweep.backends import DaskBackend

    be = DaskBackend(local_workers=2, timeout=120)
    yield be
    be.close()


def test_local_cluster_matches_embedded_backends(dask_backend):
    ref = run_sweep(spec(), workers=1, progress=False)
    got = run_sweep(spec(), backend=dask_backend, progress=False)
    assert stats(got.rows) == stats(ref.rows)
    assert sorted(got.computed) == [0, 1, 2, 3] and got.tasks_run == 4


def test_scheduler_address_from_environment(dask_backend, monkeypatch, tmp_path):
    """DASK_SCHEDULER_ADDRESS selects the Dask backend when no other is named."""
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_backend.client.scheduler.address)
    got = run_sweep(spec(vary={"run.seed": [5, 6]}), tmp_path / "o", progress=False)
    assert got.backend.startswith("dask tcp://127.0.0.1:")
    ref = run_sweep(spec(vary={"run.seed": [5, 6]}), workers=1, progress=False)
    assert stats(got.rows) == stats(ref.rows)


def test_killed_worker_still_yields_every_point(dask_backend):
    """SIGKILL a worker while it runs a task: the scheduler re-runs it elsewhere."""
    client = dask_backend.client
    pids = client.run(os.getpid)
    long = {"scene": filament_scene(n=4, dt=1e-8, t_end=6e-4, ensemble=2)}
    sp = {**long, "vary": {"run.seed": [11, 12, 13, 14]}}
    killed = []

    def kill_one(_summary):
        if killed:
            return
        for addr, keys in client.processing().items():
            if keys and addr in pids:
                os.kill(pids[addr], signal.SIGKILL)
                killed.append(addr)
                return

    t0 = time.perf_counter()
    got = run_sweep(sp, backend=dask_backend, progress=False, on_point=kill_one)
    assert killed, "no worker was running a task when the first point finished"
    assert time.perf_counter() - t0 < 60
    assert sorted(got.summaries) == [0, 1, 2, 3]
    ref = run_sweep(sp, workers=1, progress=False)
    assert stats(got.rows) == stats(ref.rows)


# -- resume ----------------------------------------------------------------------------------------
def test_resume_computes_only_missing_points(tmp_path):
    out = tmp_path / "out"
    full = run_sweep(spec(), out, workers=1, progress=False)
    for i in (1, 3):
        (out / "points" / f"{i}.json").unlink()
    kept = {i: (out / "points" / f"{i}.json").stat().st_mtime_ns for i in (0, 2)}
    again = run_sweep(spec(), out, workers=1, progress=False, resume=True)
    assert again.computed == [1, 3] and again.reused == [0, 2] and again.tasks_run == 2
    assert {i: (out / "points" / f"{i}.json").stat().st_mtime_ns for i in (0, 2)} == kept
    assert stats(again.rows) == stats(full.rows)
    # a changed spec does not reuse stale points
    other = run_sweep(spec(replicas=3), out, workers=1, progress=False, resume=True)
    assert other.computed == [0, 1, 2, 3]


def test_interrupted_sweep_resumes_where_it_stopped(tmp_path):
    out = tmp_path / "out"
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec()))

    def stop_after_two(s):
        if len(list((out / "points").glob("*.json"))) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(path, out, workers=1, progress=False, on_point=stop_after_two)
    assert sorted(p.name for p in (out / "points").glob("*.json")) == ["0.json", "1.json"]
    assert not (out / "results.csv").exists()
    assert cmd_sweep(args(path, out, resume=True)) == 0
    again = run_sweep(path, out, workers=1, progress=False, resume=True)
    assert again.computed == [] and again.reused == [0, 1, 2, 3]
    assert stats(again.rows) == stats(run_sweep(path, workers=1, progress=False).rows)


class _StopAfter(Backend):
    """In-process backend that is interrupted after ``n`` tasks."""

    def __init__(self, n):
        self.n, self.inner = n, InProcess()

    def run(self, fn, tasks):
        for k, (key, res) in enumerate(self.inner.run(fn, tasks)):
            if k == self.n:
                raise KeyboardInterrupt
            yield key, res


def test_resume_keeps_finished_tasks_of_split_points(tmp_path):
    out = tmp_path / "out"
    sp = spec(layout="split", replicas=3, vary={"run.seed": [1, 2]})
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sp, out, backend=_StopAfter(4), progress=False)
    assert [p.name for p in (out / "points").glob("*.json")] == ["0.json"]
    assert [p.name for p in (out / "tasks").glob("*.json")] == ["1.0-0.json"]
    again = run_sweep(sp, out, workers=1, progress=False, resume=True)
    assert again.computed == [1] and again.tasks_run == 2
    assert not list((out / "tasks").glob("*.json"))
    assert stats(again.rows) == stats(run_sweep(sp, workers=1, progress=False).rows)


def test_cli_writes_table_and_points(tmp_path, capsys):
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump(tiny()))
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"scene": "base.yaml", "vary": {EI: [50.0, 100.0]}}))
    assert cmd_sweep(args(path, tmp_path / "o", quiet=False)) == 0
    out = capsys.readouterr().out
    assert "2 points x 1 replicas" in out and "2 computed" in out
    assert sorted(p.name for p in (tmp_path / "o" / "points").iterdir()) == ["0.json", "1.json"]
    s = json.loads((tmp_path / "o" / "points" / "1.json").read_text())
    assert s["values"] == {EI: 100.0} and s["observables"]["midpoint_w2"]["sem"] > 0
    assert s["scene"]["model"]["filaments"][0]["material"]["EI"] == 100.0


def test_unbuildable_point_fails_naming_the_point(tmp_path, monkeypatch):
    """The stability limit is checked up front (or by the task), the point's values named."""
    import femld.sweep.runner as runner

    sp = spec(vary={"integrator.dt": [1e-8, 1e-6]})
    msg = r"sweep point 1 \(integrator.dt = 1e-06\): .*stability limit"
    with pytest.raises(SceneError, match=msg):
        run_sweep(sp, tmp_path / "o", workers=1, progress=False)
    assert not (tmp_path / "o" / "points").exists()
    monkeypatch.setattr(runner, "PREFLIGHT_MAX_ELEMENTS", 0)  # no preflight: the task says so
    with pytest.raises(SceneError, match=msg):
        run_sweep(sp, tmp_path / "o", workers=1, progress=False)


# -- a sweep point starts where `femld run` starts ------------------------------------------------
def _crossed_shear_scene(frame: str) -> dict:
    """Two crossed filaments welded at the crossing, sheared by gamma = 0.02, no bath:
    a deterministic relaxation from the affine start."""
    mat = {"EI": 1.0, "EA": 100.0}
    return {
        "model": {
            "element": "beam2d",
            "element_options": {"frame": frame},
            "filaments": [
                {"id": "a", "points": [[0, 0], [0.5, 0.5], [1, 1]], "element_size": 0.25,
                 "material": mat},
                {"id": "b", "points": [[1, 0], [0.5, 0.5], [0, 1]], "element_size": 0.25,
                 "material": mat},
            ],
            "crosslinks": [{"type": "rigid", "nodes": [["a", 3], ["b", 3]]}],
            "shear": {"gamma": 0.02},
        },
        "integrator": {"type": "implicit", "dt": 2e-3},
        "run": {"t_end": 0.1, "ensemble": 1, "seed": 3, "sample_every": 5},
        "observe": [{"name": "shear_force"}],
    }  # fmt: skip


@pytest.mark.parametrize("frame", ["fixed", "corotational"])
def test_sweep_point_equals_femld_run(tmp_path, frame):
    from femld.cli import main

    scene = _crossed_shear_scene(frame)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    ran = json.loads((tmp_path / "run" / "summary.json").read_text())["observables"]
    sw = {"scene": scene, "vary": {"run.seed": [3]}, "replicas": 1}
    run_sweep(load_spec(sw), tmp_path / "sweep", workers=1, progress=False)
    point = json.loads((tmp_path / "sweep" / "points" / "0.json").read_text())
    key = next(iter(ran))
    assert abs(ran[key]["mean"]) > 0
    assert point["observables"][key]["mean"] == pytest.approx(ran[key]["mean"], rel=1e-12)
