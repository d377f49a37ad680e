"""Recording (.rrd), replay, re-simulation, ParaView export, checkpoints and resume."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import Crash, CrashAt, filament_scene

pytest.importorskip("rerun", reason="recording tests need the 'record' extra (rerun-sdk)")

import femld  # noqa: E402
from femld.api import build_integrator  # noqa: E402
from femld.recording.checkpoint import (  # noqa: E402
    CheckpointError,
    CheckpointReporter,
    load_checkpoint,
    resume,
    samples_path,
)
from femld.recording.replay import RecordingError, load, replay_summary, resimulate  # noqa: E402
from femld.reporters.rerun import RerunReporter  # noqa: E402


# -- helpers -------------------------------------------------------------------------------------
def femld_cli(argv: list[str]) -> int:
    """``femld.cli.main``."""
    from femld import cli

    return cli.main(argv)


def scene_dict(**kw):
    base = dict(n=4, dt=1e-8, t_end=2e-6, ensemble=3, sample_every=10)
    base.update(kw)
    return filament_scene(**base)


def make_sim(d, reporters=()):
    sc = femld.Scene.model_validate(d)
    model = sc.compile()
    integ = build_integrator(model, sc.integrator)
    return sc, femld.Simulation(model, integ, sc.run, sc.observe, reporters=list(reporters))


def write_scene(tmp_path, d, name="scene.yaml") -> str:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d))
    return str(p)


def strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_s", "replay", "resumed_from")}


def chunk_table(path):
    """Every chunk of a recording as comparable plain data (ids included)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    def plain(col):
        return (col.view(pa.int64()) if pa.types.is_duration(col.type) else col).to_pylist()

    out = []
    for ch in RrdReader(path).stream():
        rb = ch.to_record_batch()
        cols = {n: plain(rb.column(n)) for n in sorted(rb.schema.names)}
        out.append((ch.entity_path, ch.id, ch.timeline_names, cols))
    return sorted(out, key=lambda c: (c[0], c[1]))


def rewrite_static(src, dst, entity: str, column: str, fn):
    """Copy a recording, replacing one static text value (``fn(old) -> new``)."""
    import pyarrow as pa
    from rerun.chunk import Chunk, LazyChunkStream, RrdReader

    chunks = []
    for ch in RrdReader(src).stream():
        if ch.entity_path == "/" + entity:
            rb = ch.to_record_batch()
            i = rb.schema.get_field_index(column)
            f = rb.schema.field(i)
            new = pa.array([[fn(v[0])] for v in rb.column(i).to_pylist()], type=f.type)
            (ch,) = Chunk.from_record_batch(rb.set_column(i, f, new))
        chunks.append(ch)
    LazyChunkStream.from_iter(chunks).write_rrd(
        dst, application_id="femld", recording_id="tampered"
    )


# -- recording round trip ------------------------------------------------------------------------
DIMS = {"2d": {}, "3d": {"points": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))}}


@pytest.mark.parametrize("dim", sorted(DIMS))
def test_run_record_replay_gives_the_same_summary(tmp_path, dim):
    d = scene_dict(observe=("midpoint_w2", "energy", "end_to_end"), **DIMS[dim])
    rrd = tmp_path / "run.rrd"
    args = ["run", write_scene(tmp_path, d), "--out", str(tmp_path / "o1"), "--quiet"]
    assert femld_cli(args + ["--rerun", str(rrd), "--rerun-every", "10"]) == 0
    assert femld_cli(["replay", str(rrd), "--out", str(tmp_path / "o2"), "--quiet"]) == 0
    s1 = json.loads((tmp_path / "o1" / "summary.json").read_text())
    s2 = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert strip(s1) == strip(s2)
    assert s2["replay"]["frames_used"] == 21

    rec = load(rrd)
    assert rec.complete and rec.error == ""
    assert rec.version == femld.__version__ and rec.seed == 1 and rec.every == 10
    assert list(rec.steps) == list(range(0, 201, 10))
    assert rec.q.dtype == np.float64 and rec.q.shape[:2] == (21, 3)
    assert rec.scene == femld.Scene.model_validate(d)
    assert json.loads(rec.meta["integrator"]) == {"type": "euler-maruyama", "dt": 1e-8}
    # the recorded ensemble means are those of the run
    np.testing.assert_allclose(
        np.nanmean(rec.observables["energy"]), s1["observables"]["energy"]["mean"], rtol=1e-12
    )
    # resimulation reproduces every state bitwise
    assert femld_cli(["replay", str(rrd), "--resimulate", "--quiet"]) == 0


def test_recording_matches_the_states_bitwise_and_has_no_clock(tmp_path):
    from femld.reporters import MemoryReporter

    mem = MemoryReporter(every=7)
    _, sim = make_sim(scene_dict(), [RerunReporter(tmp_path / "a.rrd", 7), mem])
    sim.run()
    rec = load(tmp_path / "a.rrd")
    assert np.array_equal(rec.steps, mem.steps)
    assert rec.q.tobytes() == mem.q.tobytes()
    assert rec.times.tobytes() == mem.times.tobytes()
    for _, _, timelines, _ in chunk_table(tmp_path / "a.rrd"):
        assert set(timelines) <= {"step", "sim_time"}  # no log_time / log_tick


def test_same_seed_gives_identical_recordings(tmp_path):
    for name, batch in (("a", 256), ("b", 256), ("c", 4)):
        _, sim = make_sim(
            scene_dict(), [RerunReporter(tmp_path / f"{name}.rrd", 10, batch_frames=batch)]
        )
        sim.run()
    assert chunk_table(tmp_path / "a.rrd") == chunk_table(tmp_path / "b.rrd")
    a, c = load(tmp_path / "a.rrd"), load(tmp_path / "c.rrd")  # other batching: same frames
    assert a.q.tobytes() == c.q.tobytes() and np.array_equal(a.steps, c.steps)
    for k in a.observables:
        assert a.observables[k].tobytes() == c.observables[k].tobytes()


def test_changing_the_stored_scene_makes_resimulation_fail(tmp_path, capsys):
    rrd = tmp_path / "run.rrd"
    _, sim = make_sim(scene_dict(), [RerunReporter(rrd, 10)])
    sim.run()
    bad = tmp_path / "tampered.rrd"
    rewrite_static(
        rrd, bad, "femld/scene", "TextDocument:text", lambda t: t.replace("EI: 100.0", "EI: 100.5")
    )
    assert load(bad).scene.model.filaments[0].material.EI == 100.5
    assert femld_cli(["replay", str(bad), "--resimulate", "--quiet"]) == 1
    err = capsys.readouterr().err
    # the run starts from an equilibrium draw, which depends on EI: the states differ at once
    assert "differs from the recording at step 0" in err and "Traceback" not in err
    mismatch, _ = resimulate(load(bad))
    assert mismatch.step == 0


def test_sigterm_leaves_a_readable_recording(tmp_path):
    d = scene_dict(t_end=1.0, ensemble=2)  # 1e8 steps: runs until killed
    rrd = tmp_path / "killed.rrd"
    script = textwrap.dedent(
        f"""
        import json
        import femld
        from femld.api import build_integrator
        from femld.reporters.rerun import RerunReporter
        sc = femld.Scene.model_validate(json.loads({json.dumps(json.dumps(d))}))
        m = sc.compile()
        rep = RerunReporter({str(rrd)!r}, every=10, flush_seconds=0.05)
        sim = femld.Simulation(m, build_integrator(m, sc.integrator), sc.run, sc.observe,
                               reporters=[rep])
        print("running", flush=True)
        sim.run()
        """
    )
    p = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert p.stdout.readline().strip() == "running"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # until a few batches are on disk
            time.sleep(0.2)
            with contextlib.suppress(RecordingError):  # caught in the middle of a write
                if rrd.exists() and load(rrd).n_frames >= 20:
                    break
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + signal.SIGTERM, err
    rec = load(rrd)
    assert not rec.complete and "SystemExit" in rec.error
    assert rec.n_frames >= 2 and rec.steps[0] == 0
    assert np.all(np.diff(rec.steps) == 10)
    assert femld_cli(["replay", str(rrd), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    keep = rec.steps <= 300  # keep the bitwise check short
    rec.steps, rec.times, rec.q = rec.steps[keep], rec.times[keep], rec.q[keep]
    assert resimulate(rec) == (None, int(keep.sum()))


# -- bad recordings ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def good_rrd(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "good.rrd"
    _, sim = make_sim(scene_dict(), [RerunReporter(p, 10)])
    sim.run()
    return p


def _bad_files(tmp: Path, good: Path):
    import rerun as rr

    (tmp / "empty.rrd").write_bytes(b"")
    (tmp / "text.rrd").write_text("model: {}\n" * 50)
    data = good.read_bytes()
    (tmp / "truncated.rrd").write_bytes(data[: len(data) // 2])
    rec = rr.RecordingStream("someone-else", recording_id="x", send_properties=False)
    rec.save(tmp / "foreign.rrd")
    rec.log("points", rr.Points2D([[0, 0], [1, 1]]), static=True)
    rec.flush()
    rec.disconnect()
    rewrite_static(good, tmp / "newer.rrd", "femld/meta", "femld_version", lambda v: "99.0.0")
    return {
        "missing": (tmp / "none.rrd", "does not exist"),
        "empty": (tmp / "empty.rrd", "rrd"),
        "text": (tmp / "text.rrd", "not a rerun recording"),
        "truncated": (tmp / "truncated.rrd", "truncated or corrupted"),
        "foreign": (tmp / "foreign.rrd", "not one of femld"),
        "newer": (
            tmp / "newer.rrd",
            f"femld 99.0.0, which is newer than this femld {femld.__version__}",
        ),
    }


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "foreign", "newer"])
def test_bad_recordings_exit_2_with_a_clear_message(tmp_path, good_rrd, kind, capsys):
    path, needle = _bad_files(tmp_path, good_rrd)[kind]
    with pytest.raises(RecordingError, match="."):
        load(path)
    for cmd in (["replay", str(path)], ["export", str(path), "--vtu", str(tmp_path / "v")]):
        assert femld_cli(cmd) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1


# -- ParaView export -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [{}, {"EA": 1e4}, {"points": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))}],
    ids=["2d-linear", "2d-EA", "3d-linear"],
)
def test_vtu_frames_match_the_states(tmp_path, kw):
    meshio = pytest.importorskip("meshio")
    from femld.reporters.vtu import element_fields

    d = scene_dict(t_end=5e-7, observe=("midpoint_w2",), **kw)
    rrd = tmp_path / "run.rrd"
    _, sim = make_sim(d, [RerunReporter(rrd, 10)])
    sim.run()
    assert femld_cli(["export", str(rrd), "--vtu", str(tmp_path / "vtu"), "--member", "1"]) == 0
    rec = load(rrd)
    model = rec.model
    pvd = ET.parse(tmp_path / "vtu" / "frames.pvd").getroot()
    sets = pvd.findall("./Collection/DataSet")
    assert [float(s.get("timestep")) for s in sets] == list(rec.times)
    X3 = np.pad(model.X, ((0, 0), (0, 3 - model.dimension)))
    trans = np.asarray(model.elements.translation_dofs)
    for i, s in enumerate(sets):
        m = meshio.read(tmp_path / "vtu" / s.get("file"))
        x = model.full(rec.q[i])[1]
        u = x.reshape(-1, model.node_dofs)[:, trans]
        disp = m.point_data["displacement"]
        assert np.array_equal(disp[:, : model.dimension], u)
        np.testing.assert_allclose(m.points - disp, X3, atol=1e-15)
        assert np.array_equal(m.cells_dict["line"], model.element_nodes)
        f = element_fields(model, x)
        assert np.array_equal(m.cell_data["curvature"][0], f["curvature"])
        assert np.array_equal(m.cell_data["axial_force"][0], f["axial_force"])
        assert np.array_equal(m.cell_data["filament_id"][0], np.zeros(model.n_elements))
    if "EA" in kw:
        assert np.any(f["axial_force"] != 0)
    else:
        assert np.all(f["axial_force"] == 0)
    assert np.any(f["curvature"] != 0)


def test_curvature_of_a_circular_arc_rotation_field():
    # rotations theta = kappa * s along a straight 2D filament: mean curvature kappa everywhere
    sc = femld.Scene.model_validate(scene_dict(n=5))
    model = sc.compile()
    from femld.reporters.vtu import element_fields

    x = np.zeros(model.n_full)
    s = model.X[:, 0]
    x[2::3] = 0.7 * s
    np.testing.assert_allclose(element_fields(model, x)["curvature"], 0.7, rtol=1e-12)


# -- plot and view -------------------------------------------------------------------------------
def test_plot_writes_a_png(tmp_path, good_rrd):
    out = tmp_path / "fig.png"
    assert femld_cli(["plot", str(good_rrd), "--out", str(out), "--quiet"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_view_without_display_exits_2(good_rrd, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert femld_cli(["view", str(good_rrd)]) == 2
    assert "needs a display" in capsys.readouterr().err


# -- checkpoints ---------------------------------------------------------------------------------
CK_SCENE = scene_dict(t_end=1.2e-6, ensemble=2, sample_every=5, observe=("midpoint_w2", "energy"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run (and its recording) that resumed runs must reproduce."""
    tmp = tmp_path_factory.mktemp("ref")
    _, sim = make_sim(CK_SCENE, [RerunReporter(tmp / "ref.rrd", 5)])
    res = sim.run()
    return res, load(tmp / "ref.rrd")


@settings(max_examples=6, deadline=None)
@given(ck_every=st.integers(3, 60), crash=st.integers(1, 119))
def test_resume_is_bitwise_identical(reference, ck_every, crash):
    ref, ref_rec = reference
    crash = max(crash, ck_every + 1)
    with tempfile.TemporaryDirectory() as tmp:
        ck, rrd = Path(tmp) / "ck.npz", Path(tmp) / "run.rrd"
        opts = {"rerun": str(rrd), "rerun_every": 5}
        reps = [
            CheckpointReporter(ck, ck_every, options=opts),
            RerunReporter(rrd, 5),
            CrashAt(crash),
        ]
        _, sim = make_sim(CK_SCENE, reps)
        with pytest.raises(Crash):
            sim.run()
        saved = load_checkpoint(ck)
        assert saved.step == crash - crash % ck_every
        assert load(rrd).n_frames < ref_rec.n_frames  # the crashed recording is partial
        r = resume(ck)
        assert r.result.state.q.tobytes() == ref.state.q.tobytes()
        assert r.result.state.step == ref.state.step
        assert strip(r.summary) == strip(ref.summary)
        rec = load(rrd)  # the continued recording equals the uninterrupted one
        assert rec.complete
        assert np.array_equal(rec.steps, ref_rec.steps)
        assert rec.q.tobytes() == ref_rec.q.tobytes()
        assert rec.times.tobytes() == ref_rec.times.tobytes()
        for k, v in ref_rec.observables.items():
            assert rec.observables[k].tobytes() == v.tobytes()


@pytest.mark.parametrize(
    "kw",
    [
        {"EA": 1e4},
        {"integrator": "implicit"},
        {"EA": 1e4, "xi_axial": 0.5, "integrator": "finite-axial-drag"},
        {"EA": 1e4, "points": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))},
        {"integrator": "metropolis"},
        {"EA": 1e4, "integrator": "metropolis"},
        {"EA": 1e4, "integrator": "metropolis", "points": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))},
    ],
    ids=[
        "2d-EA",
        "implicit",
        "finite-axial-drag",
        "3d-EA",
        "metropolis",
        "metropolis-EA",
        "metropolis-3d-EA",
    ],
)
def test_resume_other_paths_is_bitwise_identical(tmp_path, kw):
    d = scene_dict(t_end=1.5e-6, ensemble=2, sample_every=5, **kw)
    ref = make_sim(d)[1].run()
    ck = tmp_path / "ck.npz"
    _, sim = make_sim(d, [CheckpointReporter(ck, 33), CrashAt(80)])
    with pytest.raises(Crash):
        sim.run()
    r = resume(ck)
    assert r.result.state.q.tobytes() == ref.state.q.tobytes()
    assert strip(r.summary) == strip(ref.summary)
    if kw.get("integrator") == "metropolis":  # the accept/reject count is part of the state
        assert r.result.state.accepted.tobytes() == ref.state.accepted.tobytes()
        assert r.summary["acceptance"] == ref.summary["acceptance"]


def test_checkpoint_cli_run_and_resume(tmp_path):
    scene = write_scene(tmp_path, CK_SCENE)
    ck = tmp_path / "ck.npz"
    out = ["--out", str(tmp_path / "o1"), "--quiet"]
    assert femld_cli(["run", scene, *out, "--checkpoint", str(ck), "--checkpoint-every", "40"]) == 0
    s1 = json.loads((tmp_path / "o1" / "summary.json").read_text())
    c = load_checkpoint(ck)
    assert c.step == 120 and c.options["checkpoint_every"] == 40
    assert c.rng_state["bit_generator"] == "PCG64"
    # resuming a finished run reproduces its summary
    assert femld_cli(["resume", str(ck), "--out", str(tmp_path / "o2"), "--quiet"]) == 0
    s2 = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert strip(s1) == strip(s2)
    assert femld_cli(["run", scene, *out, "--checkpoint", str(ck), "--checkpoint-every", "0"]) == 2
    assert (
        femld_cli(["run", scene, *out, "--rerun", str(tmp_path / "r.rrd"), "--rerun-every", "0"])
        == 2
    )


def _ck(tmp_path) -> Path:
    ck = tmp_path / "ck.npz"
    _, sim = make_sim(CK_SCENE, [CheckpointReporter(ck, 50), CrashAt(70)])
    with pytest.raises(Crash):
        sim.run()
    assert load_checkpoint(ck).step == 50
    return ck


def _flip_byte(path: Path, where: float = 0.5):
    data = bytearray(path.read_bytes())
    data[int(len(data) * where)] ^= 0x01
    path.write_bytes(bytes(data))


def _forge_q(ck: Path, seal: bool):
    import io

    from femld.recording.checkpoint import _seal

    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"].copy()
    arrays["q"][0, 0] += 1e-12
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # a well-formed npz whose payload checksum no longer matches
    ck.write_bytes(_seal(buf.getvalue()) if seal else buf.getvalue())


@pytest.mark.parametrize(
    "damage",
    [
        lambda ck: _flip_byte(ck, 0.5),
        lambda ck: _flip_byte(ck, 0.9),
        lambda ck: _forge_q(ck, seal=False),
        lambda ck: _forge_q(ck, seal=True),
        lambda ck: _flip_byte(samples_path(ck), 0.3),
        lambda ck: samples_path(ck).write_bytes(samples_path(ck).read_bytes()[:40]),
        lambda ck: ck.write_bytes(ck.read_bytes()[:100]),
    ],
    ids=[
        "byte-mid",
        "byte-end",
        "forged",
        "forged-sealed",
        "samples-byte",
        "samples-cut",
        "truncated",
    ],
)
def test_corrupted_checkpoint_is_refused(tmp_path, damage, capsys):
    ck = _ck(tmp_path)
    damage(ck)
    with pytest.raises(CheckpointError):
        load_checkpoint(ck)
    assert femld_cli(["resume", str(ck), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert ("corrupted" in err or "truncated" in err) and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_missing_or_newer_checkpoint_is_refused(tmp_path, capsys):
    assert femld_cli(["resume", str(tmp_path / "none.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    ck = _ck(tmp_path)
    from femld.recording.checkpoint import _write_atomic

    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files if k != "sha256"}
    arrays["femld_version"] = np.array("99.0.0")
    _write_atomic(ck, arrays)
    assert femld_cli(["resume", str(ck)]) == 2
    err = capsys.readouterr().err
    assert "99.0.0" in err and femld.__version__ in err


def test_checkpoint_is_written_atomically(tmp_path, monkeypatch):
    ck = _ck(tmp_path)
    before = ck.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    from femld.recording.checkpoint import _write_atomic

    with pytest.raises(OSError):
        _write_atomic(ck, {"x": np.zeros(3)})
    assert ck.read_bytes() == before  # the previous checkpoint is intact
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_replay_summary_with_sparser_recording(tmp_path):
    # every = 2 * sample_every: statistics over the recorded frames only
    _, sim = make_sim(scene_dict(), [RerunReporter(tmp_path / "a.rrd", 20)])
    res = sim.run()
    s = replay_summary(load(tmp_path / "a.rrd"))
    assert s["observables"]["midpoint_w2"]["n_samples"] == 11
    assert res.summary["observables"]["midpoint_w2"]["n_samples"] == 21


def test_an_interrupted_resume_says_its_summary_covers_the_resumed_part(tmp_path, monkeypatch):
    """SIGINT during ``femld resume``: exit 130, and the partial summary names the part it
    covers (from the checkpoint's step on), not the whole run."""
    from femld.simulation import Simulation

    ck = _ck(tmp_path)  # checkpoint at step 50
    real = Simulation._run

    def interrupted(self, state):
        calls = {"n": 0}
        advance = self.integrator.advance

        def stop(st, n):
            calls["n"] += 1
            if calls["n"] > 2:
                raise KeyboardInterrupt
            return advance(st, n)

        self.integrator.advance = stop
        return real(self, state)

    monkeypatch.setattr(Simulation, "_run", interrupted)
    out = tmp_path / "o"
    assert femld_cli(["resume", str(ck), "--out", str(out), "--quiet"]) == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["covers"]["part"] == "resumed" and s["covers"]["from_step"] == 50
    assert "from step 50 on only" in s["covers"]["note"] and "error" in s
