"""Command line: run, solve, validate; bad input gives exit code 2 and no traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml
from scenes import filament_scene

from femld.cli import main


def write(tmp_path, d, name="scene.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d))
    return str(p)


def test_run_writes_summary(tmp_path, capsys):
    d = filament_scene(n=4, dt=1.5e-8, t_end=3e-5, ensemble=8, sample_every=10)
    code = main(["run", write(tmp_path, d), "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(s["observables"]["midpoint_w2"]) >= {"mean", "sem"}
    assert s["steps"] == 2000 and s["wall_s"] > 0
    assert s["observables"]["midpoint_w2"]["sem"] > 0


def test_solve_writes_static_summary(tmp_path):
    d = filament_scene(
        n=4, bath=False, loads=[{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}]
    )
    d["observe"] = ["midpoint_deflection"]
    assert main(["solve", write(tmp_path, d), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["observables"]["midpoint_deflection"]["mean"] == pytest.approx(-5 / 38400, rel=1e-10)


def test_validate_lists_terms_and_limit(tmp_path, capsys):
    d = filament_scene(n=10, dt=4e-10, t_end=5e-4, ensemble=64)
    assert main(["validate", write(tmp_path, d)]) == 0
    out = capsys.readouterr().out
    assert "active physics terms: bending, thermal noise (element)" in out
    assert "stability limit: dt < 7.93651e-10" in out


BAD_CLI = [
    (lambda d: d["model"]["filaments"][0]["material"].update(EI=0.0), "EI"),
    (lambda d: d["integrator"].update(dt=1e-6), "stability limit"),
    (lambda d: d["model"].update(element="nope"), "known element types: beam2d"),
    (lambda d: d["model"]["supports"].pop(), "free rigid-body mode"),
    (lambda d: d.update(observe=["w9"]), "known observables"),
]


@pytest.mark.parametrize("k", range(len(BAD_CLI)))
def test_bad_input_exit_2_without_traceback(tmp_path, k):
    mutate, needle = BAD_CLI[k]
    d = filament_scene(n=4, dt=1e-8, t_end=1e-6)
    mutate(d)
    path = write(tmp_path, d)
    p = subprocess.run(
        [sys.executable, "-m", "femld.cli", "run", path, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_missing_file_exit_2(tmp_path):
    assert main(["validate", str(tmp_path / "none.yaml")]) == 2


def test_nonfinite_run_stops_with_step_and_keeps_samples(tmp_path, monkeypatch):
    import numpy as np

    import femld
    from femld.integrators.euler_maruyama import EulerMaruyama
    from femld.simulation import NonFiniteError

    orig = EulerMaruyama.advance

    def poisoned(self, state, n):
        new = orig(self, state, n)
        if new.step >= 500:
            new.q[0, 3] = np.nan
        return new

    monkeypatch.setattr(EulerMaruyama, "advance", poisoned)
    sc = femld.Scene.model_validate(
        filament_scene(n=4, dt=1e-8, t_end=1e-5, ensemble=2, sample_every=100)
    )
    with pytest.raises(NonFiniteError, match=r"step 400 .* and step 500") as e:
        femld.run_scene(sc)
    assert "filament 'f1' node" in str(e.value)
    assert len(e.value.result.times) == 5


def test_validate_reports_time_scales_and_recommendations(tmp_path, capsys):
    d = filament_scene(n=10, dt=4e-10, t_end=5e-4, ensemble=4)
    assert main(["validate", write(tmp_path, d)]) == 0
    out = capsys.readouterr().out
    assert "tau_1 = 0.000102658" in out
    assert "recommended dt for 1 % accuracy, implicit theta=0.5: 3.56e-05" in out


def test_run_dt_auto_uses_recommendation(tmp_path, capsys):
    d = filament_scene(
        n=4,
        dt=1e-9,
        t_end=4e-4,  # about 11 steps of the recommended dt (a run shorter than one is refused)
        ensemble=2,
        sample_every=1,
        integrator="implicit",
        noise="consistent",
    )
    code = main(["run", write(tmp_path, d), "--out", str(tmp_path / "o"), "--dt", "auto"])
    assert code == 0
    out = capsys.readouterr().out
    import femld
    from femld.timestep import recommend_dt

    model = femld.Scene.model_validate(d).compile()
    dt, _ = recommend_dt(model, "implicit", 0.01, 0.5)
    assert f"dt = {dt:.6g} (implicit)" in out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["dt"] == pytest.approx(dt)


def test_scene_record_key_records_and_replay_reproduces_summary(tmp_path):
    pytest.importorskip("rerun")
    d = filament_scene(n=4, dt=1e-8, t_end=4e-6, ensemble=3, sample_every=20)
    d["record"] = {"rerun": str(tmp_path / "run.rrd")}  # every defaults to run.sample_every
    assert main(["run", write(tmp_path, d), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert main(["replay", str(tmp_path / "run.rrd"), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    a = json.loads((tmp_path / "o" / "summary.json").read_text())["observables"]
    b = json.loads((tmp_path / "r" / "summary.json").read_text())["observables"]
    assert a == b


def test_an_unknown_option_is_answered_with_the_subcommands_usage(tmp_path, capsys):
    from pathlib import Path

    scene = str(Path(__file__).resolve().parents[1] / "examples" / "first_run.yaml")
    with pytest.raises(SystemExit) as e:
        main(["run", scene, "--out", str(tmp_path / "o"), "--bogus"])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert "usage: femld run" in err and "femld run: error: unrecognized arguments: --bogus" in err
    assert not (tmp_path / "o").exists()


def test_every_command_has_a_description_plain_text_and_one_placeholder_per_path_kind():
    from femld.cli import build_parser
    from femld.cli.common import OUTPUTS

    parser = build_parser()
    for name, sub in parser.commands.items():
        assert sub.description, f"femld {name} has no description"
        assert "``" not in sub.format_help(), f"femld {name} --help shows reST markup"
        for attr, _, kind in OUTPUTS.get(name, []):
            (action,) = [a for a in sub._actions if a.dest == attr]
            assert action.metavar == ("DIR" if kind == "dir" else "FILE"), (name, attr)


def test_a_large_generated_network_is_reported_with_its_size(tmp_path, capsys, monkeypatch):
    import femld.cli.network as net

    monkeypatch.setattr(net, "LARGE_NETWORK", 50)
    out = tmp_path / "n.yaml"
    assert main(["network", "mikado", "-o", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "femld: warning: the generated network has" in err and "more than 50" in err
    assert out.exists()


def test_validate_tells_its_phases_and_checks_the_run_length():
    import femld
    from femld.api import validate_scene
    from femld.errors import ModelError

    d = filament_scene(n=4, dt=1e-4, t_end=1e-6, integrator="implicit")
    phases = []
    with pytest.raises(ModelError, match="shorter than one step"):
        validate_scene(femld.Scene.model_validate(d), phases.append)
    assert phases[0] == "compiling the model" and any("integrator" in p for p in phases)
