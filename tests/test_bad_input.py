"""Bad input and hard stops on the command line (issue 13).

Every refusal is one line ``femld: ...`` naming the field or argument and the fix, exit code 2
and no traceback; interrupts write the partial summary and exit 130/143; a closed output pipe
ends quietly with 141; cautions are ``femld: warning: ...`` lines and ``summary["warnings"]``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from scenes import filament_scene

import femld
from femld.cli import main

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
from fig4_buckling import TAU1, buckling_scene  # noqa: E402

TAU_HINGED = (
    1.0266e-4  # tau_1 of the hinged filament of tests/scenes.py (EI = 100, kT = xi = L = 1)
)


def write(tmp_path, d, name="scene.yaml") -> str:
    p = tmp_path / name
    p.write_text(d if isinstance(d, str) else yaml.safe_dump(d))
    return str(p)


def cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(code, err, *needles) -> None:
    """Exit 2, one ``femld:`` line, no traceback, every needle in the message."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("femld: "), err
    for n in needles:
        assert n in err, f"{n!r} not in {err!r}"


def short(**kw):
    kw.setdefault("n", 4)
    kw.setdefault("dt", 1e-8)
    kw.setdefault("t_end", 4e-4)
    kw.setdefault("ensemble", 2)
    kw.setdefault("sample_every", 200)
    return filament_scene(**kw)


def run_py(code: str, *args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code, *[str(a) for a in args]],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


# -- 1. malformed YAML ---------------------------------------------------------------------------
YAML = {
    "unbalanced bracket": ("model: {dimension: 2\n", ["line 2", "'{' opened at line 1"]),
    "unbalanced list": ("model: [1, 2\nrun: 3\n", ["'[' opened at line 1", "close it"]),
    "tab indentation": ("model:\n\tdimension: 2\n", ["line 2, column 1", "replace the tab"]),
    "bare scalar": ("hello\n", ["single value 'hello'", "'model' key"]),
    "empty file": ("", ["is empty", "'model' key"]),
}


@pytest.mark.parametrize("command", ["run", "validate"])
@pytest.mark.parametrize("case", list(YAML))
def test_malformed_yaml_is_one_line_exit_2(tmp_path, capsys, command, case):
    text, needles = YAML[case]
    path = write(tmp_path, text)
    extra = ["--out", tmp_path / "o"] if command == "run" else []
    code, out, err = cli(capsys, command, path, *extra)
    refused(code, err, "scene.yaml", *needles)
    assert "valid" not in out


def test_malformed_yaml_in_a_subprocess_has_no_traceback(tmp_path):
    path = write(tmp_path, "model:\n\tdimension: 2\n")
    p = subprocess.run(
        [sys.executable, "-m", "femld.cli", "validate", path], capture_output=True, text=True
    )
    refused(p.returncode, p.stderr, "YAML syntax error", "spaces")


def test_malformed_sweep_file_names_the_line(tmp_path, capsys):
    spec = write(tmp_path, "scene: base.yaml\nvary: {run.seed: [1, 2]\n", "sweep.yaml")
    code, _, err = cli(capsys, "sweep", spec, "--out", tmp_path / "o", "--workers", 1)
    refused(code, err, "sweep file", "YAML syntax error", "line 3")


# -- 1. non-finite times ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "field, value",
    [("t_end", float("inf")), ("burn_in", float("inf")), ("t_end", float("nan"))],
)
def test_run_times_must_be_finite(tmp_path, capsys, field, value):
    d = short()
    d["run"][field] = value
    for command in ("validate", "run"):
        extra = ["--out", tmp_path / "o"] if command == "run" else []
        code, _, err = cli(capsys, command, write(tmp_path, d), *extra)
        refused(code, err, f"run.{field}", "finite number", ".inf and .nan are not accepted")


def test_dt_must_be_finite(tmp_path, capsys):
    d = short()
    d["integrator"]["dt"] = float("inf")
    code, _, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, "integrator.dt", "finite number")


@pytest.mark.parametrize(
    "run, needles",
    [
        ({"t_end": 1e-10}, ("run.t_end = 1e-10 is shorter than one step", "dt = 1e-08")),
        (
            {"t_end": 4e-7, "burn_in": 3.9e-7, "sample_every": 16},
            ("no sample is left after run.burn_in = 3.9e-07", "one sample every 16"),
        ),
    ],
)
def test_a_run_that_cannot_give_what_it_asks_is_refused(tmp_path, capsys, run, needles):
    """No silent acceptance: t_end below one step, or a burn-in that leaves no sample."""
    d = short()
    d["run"].update(run)
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", tmp_path / "o")
    refused(code, err, *needles)
    assert not (tmp_path / "o").exists()


# -- 1. resource preflight ----------------------------------------------------------------------
@pytest.mark.parametrize("command", ["validate", "run"])
def test_huge_ensemble_is_refused_before_allocating(tmp_path, capsys, command):
    d = short(ensemble=1_000_000_000)
    extra = ["--out", tmp_path / "o"] if command == "run" else []
    code, out, err = cli(capsys, command, write(tmp_path, d), *extra)
    refused(code, err, "run.ensemble (now 1000000000)", "of memory", "is available", "at most")
    assert "valid" not in out and not (tmp_path / "o").exists()


def test_memory_preflight_names_samples_when_they_dominate(tmp_path, capsys, monkeypatch):
    from femld import resources

    d = short(ensemble=64, sample_every=1, t_end=4e-3)  # 4e5 samples x 64 members: 400 MiB
    monkeypatch.setattr(resources, "available_memory", lambda: 100 * 2**20)
    code, _, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, "samples", "100 MiB is available", "raise run.sample_every (now 1)")


def test_validate_prints_the_memory_estimate(tmp_path, capsys):
    code, out, _ = cli(capsys, "validate", write(tmp_path, short()))
    assert code == 0 and "memory: about" in out and "available" in out


# -- 1. integrator options, plot member ---------------------------------------------------------
def test_unknown_implicit_option_lists_the_options(tmp_path, capsys):
    d = short(integrator="implicit", noise="consistent")
    d["integrator"]["thetta"] = 0.5
    for command in ("validate", "run"):
        extra = ["--out", tmp_path / "o"] if command == "run" else []
        code, out, err = cli(capsys, command, write(tmp_path, d), *extra)
        refused(code, err, "['thetta']", "'implicit'", "'theta'", "'tangent_every'")
        assert "valid" not in out


@pytest.fixture
def recording(tmp_path_factory):
    pytest.importorskip("rerun")
    pytest.importorskip("matplotlib")
    tmp = tmp_path_factory.mktemp("rec")
    d = short(ensemble=4, t_end=4e-6, sample_every=50)
    rrd = tmp / "run.rrd"
    assert (
        main(["run", write(tmp, d), "--out", str(tmp / "o"), "--quiet", "--rerun", str(rrd)]) == 0
    )
    return rrd


def test_plot_member_out_of_range(recording, tmp_path, capsys):
    code, _, err = cli(capsys, "plot", recording, "--member", 99, "--out", tmp_path / "p.png")
    refused(code, err, "--member 99", "members 0..3")
    assert not (tmp_path / "p.png").exists()


# -- 2. material and bath values ----------------------------------------------------------------
def _mat(**kw):
    def f(d):
        d["model"]["filaments"][0]["material"].update(kw)

    return f


def _bath(**kw):
    def f(d):
        d["model"]["bath"].update(kw)

    return f


INF, NAN = float("inf"), float("nan")
VALUES = {
    "EI inf": (_mat(EI=INF), ["material.EI", "finite number"]),
    "EI nan": (_mat(EI=NAN), ["material.EI", "finite number"]),
    "EI 1e300": (_mat(EI=1e300), ["material.EI = 1e+300", "EI / (kT L) = 1e+300", "1e+10"]),
    "EI 1e-300": (_mat(EI=1e-300), ["material.EI = 1e-300", "EI / (kT L)", "1e-06"]),
    "EA inf": (_mat(EA=INF), ["material.EA", "finite number"]),
    "EA too stiff": (_mat(EA=1e20), ["material.EA = 1e+20", "EA L^2 / EI = 1e+18", "drop EA"]),
    "EA too soft": (_mat(EA=1e-3), ["material.EA", "EA L^2 / EI = 1e-05"]),
    "GJ nan": (_mat(GJ=NAN), ["material.GJ", "finite number"]),
    "GJ ratio": (_mat(GJ=1e12), ["material.GJ", "GJ / EI = 1e+10"]),
    "twist_bend inf": (_mat(GJ=100.0, twist_bend=INF), ["twist_bend", "finite number"]),
    "kT inf": (_bath(kT=INF), ["bath.kT", "finite number"]),
    "kT tiny": (_bath(kT=1e-200), ["bath.kT", "1e-100"]),
    "xi nan": (_bath(xi=NAN), ["bath.xi", "finite number"]),
    "xi_axial inf": (_bath(xi_axial=INF), ["bath.xi_axial", "finite number"]),
    "drag inf": (lambda d: d["model"].update(drag=INF), ["model.drag", "finite number"]),
    "load inf": (
        lambda d: d["model"]["loads"].append(
            {"type": "point", "filament": "f1", "at": 2, "force": [0.0, INF]}
        ),
        ["loads[0].point.force[1]", "finite number"],
    ),
    "load huge": (
        lambda d: d["model"]["loads"].append(
            {"type": "distributed", "filament": "f1", "q": [0.0, 1e150]}
        ),
        ["loads[0].q", "1e+150", "beyond 1e+100"],
    ),
    "point nan": (
        lambda d: d["model"]["filaments"][0].update(points=[[0.0, 0.0], [NAN, 0.0]]),
        ["points[1][0]", "finite number"],
    ),
    "displacement inf": (
        lambda d: d["model"]["supports"].__setitem__(
            1, {"type": "prescribed", "filament": "f1", "at": "end", "displacement": [0.0, INF]}
        ),
        ["displacement[1]", "finite number"],
    ),
}


@pytest.mark.parametrize("case", list(VALUES))
def test_material_bath_and_load_values_are_checked_up_front(tmp_path, capsys, case):
    mutate, needles = VALUES[case]
    d = short(EA=1e4 if case.startswith("EA") else None)
    if case.startswith("drag"):
        del d["model"]["bath"]
    mutate(d)
    code, out, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, *needles)
    assert "valid" not in out


def test_range_bounds_are_documented_in_the_field_descriptions():
    fields = femld.Material.model_fields
    assert "1e-6 .. 1e10" in fields["EI"].description
    assert "1e-2 .. 1e12" in fields["EA"].description
    assert "1e-100 .. 1e100" in femld.ThermalBath.model_fields["kT"].description


def test_sane_extremes_stay_valid(tmp_path, capsys):
    """The stiff cases of the test suite (EA L / kT = 1e9, EI / (kT L) = 1e-3) stay accepted."""
    for d in (short(EA=1e9, integrator="implicit", noise="consistent"), short(EI=1e-3)):
        code, _, err = cli(capsys, "validate", write(tmp_path, d))
        assert code == 0, err


# -- 2. output paths ----------------------------------------------------------------------------
OUT_COMMANDS = {
    "run": ["run", "{scene}", "--out", "{bad}"],
    "run --rerun": ["run", "{scene}", "--out", "{ok}", "--rerun", "{bad}/run.rrd"],
    "run --checkpoint": ["run", "{scene}", "--out", "{ok}", "--checkpoint", "{bad}/ck.npz"],
    "solve": ["solve", "{scene}", "--out", "{bad}"],
    "sweep": ["sweep", "{scene}", "--out", "{bad}", "--workers", "1"],
    "shear": ["shear", "{scene}", "--strains", "1e-3", "--out", "{bad}"],
    "replay": ["replay", "{scene}", "--out", "{bad}"],
    "export": ["export", "{scene}", "--vtu", "{bad}"],
    "plot": ["plot", "{scene}", "--out", "{bad}/p.png"],
    "network": ["network", "lattice", "--out", "{bad}/net.yaml"],
}


@pytest.mark.parametrize("case", list(OUT_COMMANDS))
def test_output_under_a_file_is_refused_before_any_work(tmp_path, capsys, case):
    """The input does not even exist: the output path is checked first."""
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    fill = {"scene": tmp_path / "missing.yaml", "bad": blocker / "sub", "ok": tmp_path / "ok"}
    argv = [a.format(**fill) for a in OUT_COMMANDS[case]]
    code, _, err = cli(capsys, *argv)
    flag = "--vtu" if case == "export" else case.split()[-1] if " " in case else "--out"
    refused(code, err, flag, "afile is a file", "choose another path")
    assert blocker.read_text() == "x"


def test_output_that_is_a_file_is_refused(tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    code, _, err = cli(capsys, "run", write(tmp_path, short()), "--out", blocker)
    refused(code, err, "--out", "existing file, not a directory")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anywhere")
def test_output_in_a_read_only_directory_is_refused(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = cli(capsys, "solve", write(tmp_path, short()), "--out", ro / "o")
        refused(code, err, "--out", "not writable")
    finally:
        ro.chmod(0o700)


# -- 2. interrupts ------------------------------------------------------------------------------
INTERRUPT = """
import os, signal, sys
from femld.integrators.euler_maruyama import EulerMaruyama
import femld.cli

sig = getattr(signal, sys.argv[1])
# a shell running this test in the background starts it with SIGINT ignored (and Python keeps
# it so): restore the interactive default, which is what the test is about
signal.signal(signal.SIGINT, signal.default_int_handler)
orig = EulerMaruyama.advance

def advance(self, state, n):
    new = orig(self, state, n)
    if new.step >= 600:
        os.kill(os.getpid(), sig)
    return new

EulerMaruyama.advance = advance
sys.exit(femld.cli.main(sys.argv[2:]))
"""


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_interrupt_writes_the_partial_summary(tmp_path, sig, code):
    d = short(t_end=1.0, sample_every=50, ensemble=2)  # 1e8 steps: only the signal ends it
    d["run"]["burn_in"] = 0.0
    out = tmp_path / "out"
    p = run_py(INTERRUPT, sig, "run", write(tmp_path, d), "--out", out, "--quiet")
    assert p.returncode == code, p.stderr
    assert "Traceback" not in p.stderr
    assert f"interrupted ({sig}) at step" in p.stderr and "partial summary written to" in p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["error"].startswith(f"interrupted ({sig})")
    w2 = s["observables"]["midpoint_w2"]
    assert w2["n_samples"] >= 10 and w2["mean"] > 0 and s["steps"] >= 500


def test_interrupt_with_no_partial_writes_nothing_and_names_the_checkpoint(tmp_path):
    d = short(t_end=1.0, sample_every=50, ensemble=2)
    out = tmp_path / "out"
    ck = tmp_path / "ck.npz"
    p = run_py(
        INTERRUPT, "SIGTERM", "run", write(tmp_path, d), "--out", out, "--quiet", "--no-partial",
        "--checkpoint", ck, "--checkpoint-every", 200,
    )  # fmt: skip
    assert p.returncode == 143, p.stderr
    assert "nothing written (--no-partial)" in p.stderr
    assert f"femld resume {ck}" in p.stderr and "checkpoint of step 400" in p.stderr
    assert not out.exists() and ck.exists()


# -- 2. broken pipe -----------------------------------------------------------------------------
def test_closed_output_pipe_is_quiet(tmp_path):
    path = write(tmp_path, short())
    r, w = os.pipe()
    os.close(r)  # like `| head` that already exited
    try:
        p = subprocess.run(
            [sys.executable, "-m", "femld.cli", "validate", path],
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        os.close(w)
    assert p.returncode == 128 + signal.SIGPIPE
    assert p.stderr == ""


# -- 2. supports, accuracy ----------------------------------------------------------------------
def test_two_supports_on_one_node_name_both(tmp_path, capsys):
    d = short()
    d["model"]["supports"].append({"type": "clamp", "filament": "f1", "at": 0})
    code, _, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, "model.supports[0] (hinge)", "model.supports[2] (clamp)", "node 0 of 'f1'")
    assert "keep one" in err


def test_the_same_support_twice_is_redundant_not_an_error(tmp_path, capsys):
    d = short()
    d["model"]["supports"].append({"type": "hinge", "filament": "f1", "at": "end"})
    code, out, err = cli(capsys, "validate", write(tmp_path, d))
    assert code == 0, err
    d["model"]["supports"][1] = {
        "type": "prescribed", "filament": "f1", "at": "end", "displacement": [0.0, 1e-3],
    }  # fmt: skip
    d["model"]["supports"][2] = dict(d["model"]["supports"][1], displacement=[0.0, 2e-3])
    code, _, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, "model.supports[1] (prescribed)", "model.supports[2] (prescribed)")
    assert "different constraints" in err


def test_supports_on_welded_nodes_conflict(tmp_path, capsys):
    mat = {"EI": 1.0, "EA": 1e4}
    d = {
        "model": {
            "filaments": [
                {"id": "a", "points": [[0, 0], [1, 0]], "n_elements": 2, "material": mat},
                {"id": "b", "points": [[1, 0], [1, 1]], "n_elements": 2, "material": mat},
            ],
            "crosslinks": [{"type": "rigid", "nodes": [["a", "end"], ["b", "start"]]}],
            "supports": [
                {"type": "clamp", "filament": "a", "at": "start"},
                {"type": "hinge", "filament": "a", "at": "end"},
                {"type": "clamp", "filament": "b", "at": "start"},
            ],
        }
    }
    code, _, err = cli(capsys, "validate", write(tmp_path, d))
    refused(code, err, "model.supports[1] (hinge)", "model.supports[2] (clamp)", "welded")


@pytest.mark.parametrize("acc", ["5", "0", "-0.1", "0.5"])
def test_accuracy_must_lie_in_0_to_half(tmp_path, capsys, acc):
    d = short(integrator="implicit", noise="consistent")
    code, _, err = cli(
        capsys, "run", write(tmp_path, d), "--out", tmp_path / "o", "--dt", "auto",
        "--accuracy", acc,
    )  # fmt: skip
    refused(code, err, f"--accuracy {float(acc):g}", "between 0 and 0.5", "0.01 for 1 %")
    assert not (tmp_path / "o").exists()


# -- 2. a diverging shared-tangent run ----------------------------------------------------------
def _diverging_shared(tmp_path) -> str:
    d = buckling_scene(0.0, 2, 10, "consistent", 0.01 * TAU1, 25 * TAU1, 5 * TAU1, 16, 1)
    d["model"]["filaments"][0]["material"]["EA"] = 1e9
    d["model"]["supports"][1]["displacement"] = [-1e-3, 0.0]
    d["integrator"] = {
        "type": "implicit",
        "dt": 0.01 * TAU1,
        "theta": 0.5,
        "tangent": "shared",
        "tangent_every": 1000,
    }
    d["run"]["start"] = "reference"
    return write(tmp_path, d)


def test_diverging_shared_tangent_is_quiet_and_counts_samples_right(tmp_path, capsys):
    out = tmp_path / "o"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, _, err = cli(capsys, "run", _diverging_shared(tmp_path), "--out", out, "--quiet")
    assert code == 1, err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], caught
    assert "Traceback" not in err and "non-finite" in err
    s = json.loads((out / "summary.json").read_text())
    n_used = s["observables"]["axial_force"]["n_samples"]
    assert n_used == 0
    assert "0 of them after run.burn_in" in s["error"]


def test_diverging_shared_tangent_prints_no_numpy_warning(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "femld.cli", "run", _diverging_shared(tmp_path), "--out",
         str(tmp_path / "o"), "--quiet"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 1
    assert "RuntimeWarning" not in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.startswith("femld: the state became non-finite")


# -- 3. warnings --------------------------------------------------------------------------------
def test_short_run_against_tau_1_warns(tmp_path, capsys):
    d = short(t_end=0.5 * TAU_HINGED, sample_every=100)
    out = tmp_path / "o"
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", out, "--quiet")
    assert code == 0
    lines = [ln for ln in err.splitlines() if ln.startswith("femld: warning: ")]
    assert any("run.t_end = 5.13e-05 is 0.5 tau_1" in ln for ln in lines), err
    s = json.loads((out / "summary.json").read_text())
    assert any("lengthen run.t_end" in w for w in s["warnings"])
    code, out_v, _ = cli(capsys, "validate", write(tmp_path, d))
    assert "warning: run.t_end" in out_v


def test_reference_start_with_short_burn_in_warns(tmp_path, capsys):
    d = short(t_end=4 * TAU_HINGED, sample_every=1000)
    d["run"]["start"] = "reference"
    out = tmp_path / "o"
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", out, "--quiet")
    assert code == 0 and "femld: warning: run.burn_in = 0 is 0 tau_1" in err
    assert "run.start: equilibrium" in err


def test_long_enough_run_has_no_time_scale_warning(tmp_path, capsys):
    """3 tau_1 is long enough for the time-scale check; its 2 members and ~30 samples are not
    enough for the chains' diagnostics, whose warning is the only one left."""
    d = short(t_end=3 * TAU_HINGED, sample_every=1000)
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", tmp_path / "o", "--quiet")
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert code == 0 and all("the chains have not mixed" in w for w in warnings), err


def _two_filaments(observe):
    fil = {"points": [[0.0, 0.0], [1.0, 0.0]], "n_elements": 4, "material": {"EI": 1.0}}
    d = {
        "model": {
            "filaments": [
                {"id": "left", **fil},
                {"id": "right", **fil, "points": [[0.0, 1.0], [1.0, 1.0]]},
            ],
            "supports": [
                {"type": "clamp", "filament": f, "at": "start"} for f in ("left", "right")
            ],
            "loads": [{"type": "point", "filament": "right", "at": "end", "force": [0, -1e-3]}],
        },
        "observe": observe,
    }
    return d


@pytest.mark.parametrize("name", ["midpoint_w2", "midpoint_deflection", "end_to_end"])
def test_per_filament_observable_needs_the_filament(tmp_path, capsys, name):
    code, _, err = cli(capsys, "solve", write(tmp_path, _two_filaments([name])), "--out", tmp_path)
    refused(code, err, f"observe: {name} measures one filament", "left, right", "filament: left")
    d = _two_filaments([{"name": name, "filament": "right"}, "energy"])
    code, _, err = cli(capsys, "solve", write(tmp_path, d), "--out", tmp_path / "o", "--quiet")
    assert code == 0, err


def test_end_to_end_of_a_linear_cantilever_exceeds_L_as_documented(tmp_path):
    from femld import registry

    d = _two_filaments([{"name": "end_to_end", "filament": "right"}])
    _, summary = femld.solve_scene(femld.Scene.model_validate(d))
    assert summary["observables"]["end_to_end[right]"]["mean"] > 1.0
    doc = registry.observables.get("end_to_end").doc
    assert "exceed" in doc and "material.EA" in doc
    assert "end_to_end" in femld.ObservableSpec.__doc__ and "exceed" in femld.ObservableSpec.__doc__


# -- 4. solve output ----------------------------------------------------------------------------
def test_solve_writes_the_displacement_field(tmp_path, capsys):
    d = _two_filaments([{"name": "midpoint_deflection", "filament": "right"}])
    out = tmp_path / "o"
    code, stdout, _ = cli(capsys, "solve", write(tmp_path, d), "--out", out)
    assert code == 0
    z = np.load(out / "displacement.npz")
    import scipy.sparse as sp

    P = sp.csr_matrix((z["P_data"], z["P_indices"], z["P_indptr"]), shape=tuple(z["P_shape"]))
    assert np.allclose(P @ z["q"] + z["x0"], z["x"])
    model = femld.Scene.model_validate(d).compile()
    assert z["X"].shape == model.X.shape and list(z["filament_ids"]) == ["left", "right"]
    idx = np.arange(len(model.X))[:, None] * int(z["node_dofs"]) + z["translation_dofs"][None]
    assert np.array_equal(z["u"], z["x"][idx])
    tip = model.filaments[1].nodes[-1]
    assert z["u"][tip, 1] == pytest.approx(-1e-3 / 3, rel=1e-9)  # F L^3 / (3 EI)
    s = json.loads((out / "summary.json").read_text())
    assert "displacement.npz" in s["files"]
    meshio = pytest.importorskip("meshio")
    mesh = meshio.read(out / "displacement.vtu")
    assert np.allclose(mesh.points[:, :2], model.X + z["u"])
    assert "displacement.vtu" in stdout


# -- 5. help ------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [[], ["run"], ["solve"], ["plot"], ["resume"], ["sweep"]])
def test_help_is_plain_text(capsys, command):
    with pytest.raises(SystemExit) as e:
        main([*command, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "``" not in out and "`" not in out and ":class:" not in out
    if not command:
        assert "semiflexible filaments and networks" in out and "exit codes" in out


# -- 6. plot ------------------------------------------------------------------------------------
@pytest.fixture
def captured_figures(monkeypatch):
    """Labels and titles of every figure femld saves."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    seen = []
    orig = Figure.savefig

    def savefig(self, fname, *a, **kw):
        seen.append(
            {
                "file": Path(fname),
                "x": [ax.get_xlabel() for ax in self.axes],
                "y": [ax.get_ylabel() for ax in self.axes],
                "titles": [ax.get_title() for ax in self.axes],
            }
        )
        return orig(self, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return seen


def test_plot_axes_have_units_tau_1_and_magnification(
    recording, tmp_path, capsys, captured_figures
):
    code, out, err = cli(capsys, "plot", recording, "--out", tmp_path / "p.png")
    assert code == 0, err
    (fig,) = captured_figures
    assert fig["x"][0].startswith("t / tau_1") and "tau_1 = 0.000102" in fig["x"][0]
    assert fig["y"][0] == "midpoint_w2 [length^2]"
    assert fig["x"][-1] == "x [length units]" and fig["y"][-1] == "y [length units]"
    assert "displacements magnified x" in fig["titles"][-1]
    assert all(fig["x"]) and all(fig["y"])


@pytest.mark.parametrize("bcs, normalised", [(("hinge", "hinge"), True), (("clamp", None), False)])
def test_plot_normalises_the_axial_force_by_the_euler_load(
    tmp_path, capsys, captured_figures, bcs, normalised
):
    pytest.importorskip("rerun")
    d = short(EA=1e4, bcs=bcs, t_end=4e-6, sample_every=50, observe=("axial_force", "energy"))
    d["integrator"]["dt"] = 2e-9
    rrd = tmp_path / "f.rrd"
    assert (
        main(
            [
                "run",
                write(tmp_path, d),
                "--out",
                str(tmp_path / "o"),
                "--quiet",
                "--rerun",
                str(rrd),
            ]
        )
        == 0
    )
    assert main(["plot", str(rrd), "--out", str(tmp_path / "f.png"), "--shapes", "0"]) == 0
    (fig,) = captured_figures
    if normalised:
        assert fig["y"][0].startswith("axial_force / F_c0") and "987" in fig["y"][0]
    else:
        assert fig["y"][0] == "axial_force [force units]"
    assert fig["y"][1] == "energy / kT"
    assert len(fig["y"]) == 2  # --shapes 0: no shape axes


def test_plot_out_directory_and_refusals(recording, tmp_path, capsys):
    d = tmp_path / "figs"
    d.mkdir()
    code, out, _ = cli(capsys, "plot", recording, "--out", d, "--quiet")
    assert code == 0 and sorted(os.listdir(d)) == ["run.png"]
    code, _, _ = cli(capsys, "plot", recording, "--out", f"{tmp_path}/new/", "--quiet")
    assert code == 0 and (tmp_path / "new" / "run.png").exists()
    code, _, err = cli(capsys, "plot", recording, "--out", tmp_path / "nodir")
    refused(code, err, "--out", "image file name ending in .png", "nodir/run.png")
    assert not list(tmp_path.glob("nodir*"))


def test_a_sweep_file_or_a_directory_given_as_the_scene_says_what_to_do(tmp_path, capsys):
    sweep = Path(__file__).resolve().parents[1] / "examples" / "sweep_fig4.yaml"
    for command in ("run", "validate", "solve"):
        extra = [] if command == "validate" else ["--out", tmp_path / "o"]
        code, _, err = cli(capsys, command, sweep, *extra)
        refused(code, err, "is a sweep file", "femld sweep", "--out DIR")
        code, _, err = cli(capsys, command, tmp_path, *extra)
        refused(code, err, "is a directory, not a scene file")


def test_an_output_path_where_nothing_can_be_created_is_refused_in_plain_words(tmp_path, capsys):
    """``os.access`` says yes to root under /proc; the probe finds out before any work."""
    if not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    scene = Path(__file__).resolve().parents[1] / "examples" / "first_run.yaml"
    code, _, err = cli(capsys, "run", scene, "--out", "/proc/femld-x")
    refused(code, err, "--out /proc/femld-x: nothing can be created under /proc")
    assert "Errno" not in err
    code, _, err = cli(
        capsys, "run", scene, "--out", tmp_path / "o", "--checkpoint", "/proc/femld-x.npz"
    )
    refused(code, err, "--checkpoint /proc/femld-x.npz: nothing can be created under /proc")
    assert ".samples" not in err and not (tmp_path / "o").exists()


def test_a_scene_without_an_integrator_gets_advice_that_runs(tmp_path, capsys):
    """The example in the message is the integrator femld would pick, at its recommended dt:
    pasted into the scene, it runs."""
    import re

    d = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "examples" / "first_run.yaml").read_text()
    )
    d.pop("integrator")
    d["run"].update(t_end=2e-3, burn_in=0.0, ensemble=4)
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", tmp_path / "o")
    refused(code, err, "the scene has no 'integrator' section", "type: metropolis")
    m = re.search(r"`integrator: \{type: (\S+), dt: ([0-9.e+-]+)\}`", err)
    d["integrator"] = {"type": m.group(1), "dt": float(m.group(2))}
    code, _, err = cli(capsys, "run", write(tmp_path, d), "--out", tmp_path / "o", "--quiet")
    assert code == 0, err
