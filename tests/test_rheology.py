"""Viscoelastic moduli: oscillatory shear against the exact zero-temperature spectrum, its
low-frequency limits, Green--Kubo against oscillatory shear (fluctuation-dissipation), the
command line and its bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from femld.cli import main as femld_cli
from femld.model import ModelError
from femld.networks.lattice import periodic_triangular_lattice
from femld.networks.periodic import linear_spectrum, periodic_modulus
from femld.networks.rheology import COLUMNS, green_kubo_moduli, oscillatory_moduli
from femld.scene import Material, Scene, ThermalBath

MAT = Material(EI=0.01, EA=10.0)


def lattice_scene(bath=None, integrator=None, run=None, **kw):
    spec = periodic_triangular_lattice(
        1.0, 3, 4, material=MAT, jitter=0.25, seed=1, bath=bath, **kw
    )
    d = {"model": spec.model_dump()}
    d["integrator"] = integrator or {"type": "implicit", "dt": 0.001, "theta": 0.5}
    if run is not None:
        d["run"] = run
    return Scene.model_validate(d)


def test_zero_temperature_oscillatory_moduli_match_the_exact_spectrum():
    sc = lattice_scene()
    m = sc.compile()
    w = [0.3, 3.0, 30.0]
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=2, transient=2, steps_per_cycle=200)
    ex = linear_spectrum(m, w)
    for r, e in zip(tab.rows(), ex, strict=True):
        # theta = 1/2: O((2 pi / N)^2) = 1e-3 in the steady response, plus O(amplitude) ~ 1e-4
        assert abs(r["G_storage"] / e.real - 1) < 1e-3, (r, e)
        assert abs(r["G_loss"] / e.imag - 1) < 2e-3, (r, e)
        assert r["G_storage_sem"] == 0.0 and r["method"] == "oscillatory"


def test_low_frequency_limits_storage_to_G0_and_loss_linear_in_omega():
    sc = lattice_scene()
    G0 = periodic_modulus(sc.compile())
    w = np.array([1e-3, 1e-2])
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=1, transient=1, steps_per_cycle=100)
    Gp = np.array(tab.G_storage)
    Gpp = np.array(tab.G_loss)
    assert np.all(np.abs(Gp / G0 - 1) < 0.01), (Gp, G0)
    slope = math.log(Gpp[1] / Gpp[0]) / math.log(10.0)
    assert abs(slope - 1) < 0.02, slope


@pytest.mark.validate
def test_green_kubo_agrees_with_oscillatory_shear_within_3_se():
    """FDT consistency on a thermal 36-element periodic network (kT = 1e-3): Green-Kubo from
    the exact sampler's equilibrium fluctuations and oscillatory shear (implicit, 16 members)
    agree at three frequencies within 3 combined standard errors; both error bars are capped
    so that a noisy estimate cannot pass."""
    bath = ThermalBath(kT=1e-3, xi=1.0, noise="consistent")
    w = [1.0, 10.0, 30.0]
    gk = green_kubo_moduli(
        lattice_scene(
            bath, {"type": "metropolis", "dt": 0.002}, {"t_end": 8.0, "ensemble": 16, "seed": 3}
        ),
        w,
        t_max=1.0,
    )
    osc = oscillatory_moduli(
        lattice_scene(
            bath,
            {"type": "implicit", "dt": 0.002, "theta": 0.5},
            {"t_end": 1.0, "ensemble": 16, "seed": 4},
        ),
        w,
        amplitude=0.03,
        cycles=8,
        transient=1,
        steps_per_cycle=100,
    )
    for a, b in zip(gk.rows(), osc.rows(), strict=True):
        for key in ("G_storage", "G_loss"):
            se = math.hypot(a[f"{key}_sem"], b[f"{key}_sem"])
            assert 0 < se < 0.05, (key, a, b)  # upper bound on the error bar
            assert abs(a[key] - b[key]) < 3 * se, (
                f"{key} at omega = {a['omega']}: green-kubo {a[key]:.4g} +- "
                f"{a[key + '_sem']:.2g}, oscillatory {b[key]:.4g} +- {b[key + '_sem']:.2g}: more "
                "than 3 combined standard errors apart"
            )


@pytest.mark.validate
def test_the_readme_thermal_cell_runs_at_the_nine_default_frequencies(tmp_path, capsys):
    """`femld network mikado --periodic --kT 1` then `femld rheology` with the defaults (nine
    frequencies 1e2..1e6): rc 0, every G' positive, every point run with at least
    MIN_STEPS_PER_CYCLE steps per cycle and its members recorded.  The same cell's Green-Kubo
    points (its metropolis chain accepts about 0.1 of its steps at the generated dt, so its
    time correlations are not the Langevin dynamics') are marked unresolved with the reason,
    never written as a confident result."""
    from femld.networks.rheology import MIN_STEPS_PER_CYCLE

    cell = tmp_path / "cellT.yaml"
    assert femld_cli(["network", "mikado", "--periodic", "--kT", "1", "-o", str(cell)]) == 0
    out = tmp_path / "o"
    assert femld_cli(["rheology", str(cell), "--out", str(out), "--quiet"]) == 0
    js = json.loads((out / "moduli.json").read_text())
    rows = js["rows"]
    assert len(rows) == 9 and js["complete"] is True
    assert all(r["G_storage"] > 0 for r in rows), [r["G_storage"] for r in rows]
    assert all(r["G_storage_sem"] > 0 for r in rows)
    assert all(p["steps_per_cycle"] >= MIN_STEPS_PER_CYCLE for p in js["points"])
    assert all(p["members"] == 4 for p in js["points"])
    gk = tmp_path / "gk"
    args = ["rheology", str(cell), "--method", "green-kubo", "--omega", "1e4,1e5"]
    assert femld_cli([*args, "--out", str(gk), "--quiet"]) == 0
    err = capsys.readouterr().err
    g = json.loads((gk / "moduli.json").read_text())
    assert g["green_kubo"]["resolved"] is False
    assert "acceptance" in err and "marked unresolved" in err, err


def test_green_kubo_names_dynamics_that_are_not_langevin():
    """The two ways a run's dynamics miss the correlation Green-Kubo needs: a Metropolis chain
    that rejects (acceptance < 0.9) and a theta > 1/2 step that damps the stiffest mode's
    variance by more than 1 %; theta = 1/2 and an accepting chain pass."""
    from femld.networks.rheology import _gk_dynamics
    from femld.scene import IntegratorSpec
    from femld.timestep import time_scales

    sc = thermal_lattice(2, 1)
    m = sc.compile()
    lam = time_scales(m).lambda_max
    metro = IntegratorSpec(type="metropolis", dt=1e-3)
    assert _gk_dynamics(m, metro, {"acceptance": 0.95}) == []
    (w,) = _gk_dynamics(m, metro, {"acceptance": 0.5})
    assert "acceptance is 0.500" in w
    half = IntegratorSpec(type="implicit", dt=10 / lam, theta=0.5)
    assert _gk_dynamics(m, half, {}) == []
    (w,) = _gk_dynamics(m, IntegratorSpec(type="implicit", dt=10 / lam, theta=1.0), {})
    assert "lambda_max dt = 10" in w and "83.3 %" in w, w  # 1 - 1/(1 + 5)
    assert _gk_dynamics(m, IntegratorSpec(type="implicit", dt=0.01 / lam, theta=1.0), {}) == []


def test_metropolis_scene_runs_implicit_with_a_warning_and_no_integrator_is_fine():
    tab = oscillatory_moduli(
        lattice_scene(integrator={"type": "metropolis", "dt": 1e-3}),
        [1.0],
        amplitude=1e-4,
        cycles=1,
        transient=1,
        steps_per_cycle=64,
    )
    assert any("implicit theta = 1/2" in w for w in tab.info["warnings"])
    sc = lattice_scene()
    bare = Scene.model_validate({"model": sc.model.model_dump()})
    a = oscillatory_moduli(bare, [3.0], amplitude=1e-4, cycles=1, transient=1)
    ex = linear_spectrum(sc.compile(), [3.0])[0]
    assert abs(a.G_storage[0] / ex.real - 1) < 2e-3


def test_rheology_cli_writes_the_contract_files(tmp_path):
    p = tmp_path / "lat.yaml"
    p.write_text(lattice_scene().to_yaml())
    out = tmp_path / "out"
    code = femld_cli(
        [
            "rheology",
            str(p),
            "--omega",
            "0.1:10:3",
            "--amplitude",
            "1e-4",
            "--cycles",
            "1",
            "--transient",
            "1",
            "--steps-per-cycle",
            "64",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    head = (out / "moduli.csv").read_text().splitlines()[0].split(",")
    assert tuple(head) == COLUMNS
    js = json.loads((out / "moduli.json").read_text())
    assert js["columns"] == list(COLUMNS) and len(js["rows"]) == 3
    assert "exact_zero_temperature" in js
    assert (out / "moduli.png").stat().st_size > 1000


def test_rheology_bad_input(tmp_path, capsys):
    p = tmp_path / "lat.yaml"
    p.write_text(lattice_scene().to_yaml())
    # beyond the Nyquist limit pi / dt of the scene's step
    assert femld_cli(["rheology", str(p), "--omega", "1e5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Nyquist limit" in err and "Traceback" not in err
    assert femld_cli(["rheology", str(p), "--omega", "0:1:3", "--out", str(tmp_path / "o")]) == 2
    assert "--omega" in capsys.readouterr().err
    assert (
        femld_cli(["rheology", str(p), "--method", "green-kubo", "--out", str(tmp_path / "o")]) == 2
    )
    assert "thermal" in capsys.readouterr().err
    with pytest.raises(ModelError, match="implicit"):
        oscillatory_moduli(
            lattice_scene(integrator={"type": "metropolis", "dt": 1e-3}),
            [1.0],
            strict_integrator=True,
        )
    for bad, what in ((["--integrator", "metropolis"], "follow a time-dependent strain"),
                      (["--theta", "0.2"], "--theta")):  # fmt: skip
        assert femld_cli(["rheology", str(p), *bad, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err, err
    with pytest.raises(ModelError, match="amplitude"):
        oscillatory_moduli(lattice_scene(), [1.0], amplitude=-1.0)


def test_drag_free_dofs_follow_the_imposed_strain():
    """A periodic Mikado cell (EA = 1e6, drag-free axial DOFs): at omega = 100, theta = 1/2, the
    loss modulus (2 % of G') matches the exact spectrum to 1 %; a lag of the fast DOFs behind
    the strain used to make it five times too large."""
    from femld.networks import mikado
    from femld.networks.paper import paper_material

    spec = mikado(
        9,
        length=2.5,
        box=(2.0, 2.0),
        seed=1,
        element_size=0.3,
        material=paper_material("ATP-120nm"),
        periodic=True,
    )
    sc = Scene.model_validate({"model": spec.model_dump()})
    m = sc.compile()
    assert len(m.fast_axial) > 0
    w = [100.0]
    ex = linear_spectrum(m, w)[0]
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=2, transient=2, steps_per_cycle=200)
    assert abs(tab.G_loss[0] / ex.imag - 1) < 0.01, (tab.G_loss[0], ex)
    assert abs(tab.G_storage[0] / ex.real - 1) < 0.005, (tab.G_storage[0], ex)


def test_plate_protocol_storage_modulus_tends_to_the_box_modulus():
    """model.shear scenes are driven through the plate: at low omega G' -> linear_modulus
    (tau = F / H^2 convention) within 1 %, and G'' grows linearly in omega."""
    from femld.networks.lattice import triangular_lattice
    from femld.networks.shear import linear_modulus
    from femld.scene import SimpleShear

    spec = triangular_lattice(1.0, 4, 4, material=MAT, shear=SimpleShear(gamma=0.0))
    sc = Scene.model_validate({"model": spec.model_dump()})
    tab = oscillatory_moduli(sc, [1e-3, 1e-2], amplitude=1e-4, cycles=1, transient=1)
    G0 = linear_modulus(spec)
    assert abs(tab.G_storage[0] / G0 - 1) < 0.01, (tab.G_storage, G0)
    assert abs(math.log(tab.G_loss[1] / tab.G_loss[0]) / math.log(10) - 1) < 0.02


# -- the subtraction technique, the start and the bounds guard ------------------------------------
def thermal_lattice(ensemble, seed):
    bath = ThermalBath(kT=1e-3, xi=1.0, noise="consistent")
    return lattice_scene(
        bath,
        {"type": "implicit", "dt": 0.002, "theta": 0.5},
        {"t_end": 1.0, "ensemble": ensemble, "seed": seed},
    )


def test_subtraction_keeps_the_mean_and_cuts_the_error_bar():
    """Paired +gamma_0 / -gamma_0 runs with common noise (32 members, kT = 1e-3, omega = 30):
    the half difference agrees with the plain estimate within 3 combined SE and its SE is at
    least 5x smaller (measured 9x for G', 17x for G''); both SE are capped."""
    sc = thermal_lattice(32, 5)
    kw = dict(amplitude=0.03, cycles=4, transient=1, steps_per_cycle=100)
    plain = oscillatory_moduli(sc, [30.0], **kw).rows()[0]
    sub = oscillatory_moduli(sc, [30.0], subtraction=True, **kw)
    assert sub.info["subtraction"] is True
    sub = sub.rows()[0]
    for key in ("G_storage", "G_loss"):
        se_p, se_s = plain[f"{key}_sem"], sub[f"{key}_sem"]
        assert 0 < se_s < se_p / 5, (key, se_p, se_s)
        assert se_p < 0.01 * plain["G_storage"], (key, se_p)  # upper bound on the error bar
        se = math.hypot(se_p, se_s)
        assert abs(plain[key] - sub[key]) < 3 * se, (
            f"{key}: plain {plain[key]:.5g} +- {se_p:.2g}, subtraction {sub[key]:.5g} +- "
            f"{se_s:.2g}: more than 3 combined standard errors apart"
        )


def test_subtraction_at_zero_temperature_is_the_odd_response():
    """Without noise the half difference is the odd part of the response: the exact spectrum
    to the same 1e-3 as the plain run (even orders of the drive cancel exactly)."""
    sc = lattice_scene()
    ex = linear_spectrum(sc.compile(), [3.0])[0]
    tab = oscillatory_moduli(sc, [3.0], amplitude=1e-2, cycles=1, transient=2, subtraction=True)
    assert abs(tab.G_storage[0] / ex.real - 1) < 1e-3 and abs(tab.G_loss[0] / ex.imag - 1) < 2e-3


def test_start_states_and_burn_in_are_used():
    """``start`` replaces the draw (its shape is checked); a burn-in at theta = 1 keeps the
    moduli within 3 SE of the run without it."""
    sc = thermal_lattice(8, 7)
    m = sc.compile()
    kw = dict(amplitude=0.03, cycles=2, transient=1, steps_per_cycle=100, subtraction=True)
    with pytest.raises(ModelError, match="start has shape"):
        oscillatory_moduli(sc, [30.0], start=np.zeros((3, m.n_red)), **kw)
    a = oscillatory_moduli(sc, [30.0], start=np.zeros((8, m.n_red)), **kw).rows()[0]
    b = oscillatory_moduli(sc, [30.0], start=np.zeros((8, m.n_red)), burn_in=1.0, **kw).rows()[0]
    for key in ("G_storage", "G_loss"):
        se = math.hypot(a[f"{key}_sem"], b[f"{key}_sem"])
        assert 0 < se < 0.01 and abs(a[key] - b[key]) < 3 * se, (key, a, b)
    with pytest.raises(ModelError, match="burn-in"):
        oscillatory_moduli(sc, [30.0], burn_in=-1.0)


def test_a_diverging_driven_run_stops_at_its_bounds(monkeypatch):
    """A step that runs away but stays finite (here: an integrator that adds 10 model sizes per
    step) is stopped once per cycle with the omega, step, member and bound named, instead of
    turning into moduli of any size."""
    from femld.integrators.implicit import Implicit

    real = Implicit.step

    def runaway(self, state):
        new = real(self, state)
        return type(new)(q=new.q + 10.0, t=new.t, step=new.step, rng=new.rng, extra=new.extra)

    monkeypatch.setattr(Implicit, "step", runaway)
    with pytest.raises(
        RuntimeError, match=r"omega = 30.*physical bounds between step 0 .*and step 100 .*member 0"
    ):
        oscillatory_moduli(
            thermal_lattice(2, 1), [30.0], cycles=1, transient=1, steps_per_cycle=100, retry=False
        )
    # with the retries: each is tried and named, the last one's bound reported (4 x the steps)
    with pytest.raises(
        RuntimeError,
        match=r"omega = 30.*tried as asked; theta = 1; the step halved; the step quartered\).*"
        r"between step 0 .*and step 400 ",
    ):
        oscillatory_moduli(
            thermal_lattice(2, 1), [30.0], cycles=1, transient=1, steps_per_cycle=100
        )


def test_a_failed_frequency_is_retried_with_theta_1_from_the_same_start(monkeypatch):
    """A Newton failure at theta = 1/2 (forced here) is retried at theta = 1 from the same
    start and random stream: the moduli equal a run asked for theta = 1 bitwise, the warning
    and points[] say what was tried; retry=False raises with the frequency named."""
    from femld.errors import ConvergenceError
    from femld.integrators.implicit import Implicit

    real = Implicit.step

    def fail_below_theta_1(self, state):
        if self.theta < 1.0:
            raise ConvergenceError("Newton did not converge in 30 iterations (forced)")
        return real(self, state)

    monkeypatch.setattr(Implicit, "step", fail_below_theta_1)
    kw = dict(cycles=1, transient=1, steps_per_cycle=32, amplitude=0.03)
    sc = thermal_lattice(2, 7)
    got = oscillatory_moduli(sc, [10.0], **kw)
    want = oscillatory_moduli(sc, [10.0], theta=1.0, **kw)
    assert got.rows() == want.rows()
    pt = got.info["points"][0]
    assert pt["integrator"]["theta"] == 1.0 and pt["steps_per_cycle"] == 32
    assert [r["tried"] for r in pt["retries"]] == ["as asked"]
    assert pt["retries"][0]["then"] == "theta = 1" and "forced" in pt["retries"][0]["error"]
    assert any("failed as asked" in w and "theta = 1" in w for w in got.info["warnings"])
    assert want.info["points"][0]["retries"] == []
    with pytest.raises(ConvergenceError, match=r"omega = 10, amplitude 0.03: .*forced"):
        oscillatory_moduli(sc, [10.0], retry=False, **kw)


def test_the_figure_keeps_non_positive_points(tmp_path):
    """A noisy thermal table whose values are all <= 0 is still drawn (symmetric-log axis),
    not refused by the log scale; the table round-trips through moduli.json."""
    from femld.networks.rheology import ModuliTable

    t = ModuliTable(info={"ensemble": 2, "complete": True})
    t.add(1.0, -3.0, -1e-3, 0.5, 0.1, "oscillatory")
    t.add(10.0, -2.0, 0.0, 0.5, 0.1, "oscillatory")
    paths = t.write(tmp_path / "o")
    assert paths["png"].stat().st_size > 0 and not list((tmp_path / "o").glob("*.tmp*"))
    back = ModuliTable.from_json(paths["json"].read_text())
    assert back.rows() == t.rows() and back.info == t.info


def test_rheology_cli_subtraction_flag(tmp_path, capsys):
    p = tmp_path / "lat.yaml"
    p.write_text(thermal_lattice(4, 2).to_yaml())
    out = tmp_path / "out"
    args = ["rheology", str(p), "--omega", "30", "--amplitude", "0.03", "--cycles", "1"]
    assert femld_cli([*args, "--subtraction", "--out", str(out), "--quiet"]) == 0
    js = json.loads((out / "moduli.json").read_text())
    assert js["subtraction"] is True and js["rows"][0]["G_storage_sem"] > 0
    assert femld_cli([*args, "--burn-in", "-1", "--out", str(out)]) == 2
    assert "--burn-in" in capsys.readouterr().err


def test_an_interrupted_rheology_run_keeps_its_finished_frequencies(tmp_path, monkeypatch, capsys):
    """SIGINT during the third frequency of a thermal run: exit 130, moduli.* hold the two
    finished ones (``"complete": false``), with the steps per cycle and members each actually
    used; ``--resume`` runs the third, and the table equals an uninterrupted run's bitwise
    (frequency k draws from seed + k); other options are refused."""
    from femld.integrators.implicit import Implicit

    p = tmp_path / "lat.yaml"
    p.write_text(thermal_lattice(2, 5).to_yaml())
    real, count = Implicit.step, []

    def stop_in_the_third(self, state):
        count.append(1)
        if len(count) > 2 * 2 * 16 + 3:  # two frequencies of 2 cycles x 16 steps, then 3 steps
            raise KeyboardInterrupt
        return real(self, state)

    monkeypatch.setattr(Implicit, "step", stop_in_the_third)
    out = tmp_path / "out"
    args = ["rheology", str(p), "--omega", "0.1:10:3", "--amplitude", "0.03", "--cycles", "1"]
    args += ["--transient", "1", "--steps-per-cycle", "16", "--out", str(out), "--quiet"]
    assert femld_cli(args) == 130
    assert "interrupted after 2 of 3 frequencies" in capsys.readouterr().err
    js = json.loads((out / "moduli.json").read_text())
    assert js["complete"] is False and len(js["rows"]) == 2
    assert [q["steps_per_cycle"] for q in js["points"]] == [16, 16]
    assert all(q["members"] == 2 for q in js["points"])
    monkeypatch.setattr(Implicit, "step", real)
    assert femld_cli([*args[:-3], "--amplitude", "0.02", "--out", str(out), "--resume"]) == 2
    assert "fingerprint differs" in capsys.readouterr().err
    assert femld_cli([*args, "--resume"]) == 0
    full = tmp_path / "full"
    assert femld_cli([*args[:-3], "--out", str(full), "--quiet"]) == 0
    a, b = (json.loads((d / "moduli.json").read_text()) for d in (out, full))
    assert a["complete"] is True and len(a["rows"]) == 3
    assert a["rows"] == b["rows"] and a["points"] == b["points"], (a["rows"], b["rows"])
    assert (out / "moduli.csv").read_text() == (full / "moduli.csv").read_text()


def test_a_frequency_the_scene_dt_resolves_in_few_steps_runs_with_a_finer_step():
    """Fewer than MIN_STEPS_PER_CYCLE steps per cycle are never written as a result: that
    point runs at 2 pi / (omega 16), and the warning says so."""
    from femld.networks.rheology import MIN_STEPS_PER_CYCLE

    sc = lattice_scene(integrator={"type": "implicit", "dt": 0.1, "theta": 0.5})
    w = 2 * math.pi / (0.1 * 4)  # 4 steps per cycle at the scene's dt
    t = oscillatory_moduli(sc, [w], 1e-4, cycles=1, transient=1)
    (pt,) = t.info["points"]
    assert pt["steps_per_cycle"] == MIN_STEPS_PER_CYCLE == 16
    assert pt["dt"] == pytest.approx(2 * math.pi / (w * 16))
    assert any("gives 4 steps per cycle; run with 16" in x for x in t.info["warnings"])


def test_a_green_kubo_run_short_against_tau_1_is_marked_unresolved():
    bath = ThermalBath(kT=1e-3, xi=1.0, noise="consistent")
    sc = lattice_scene(
        bath, {"type": "metropolis", "dt": 0.002}, {"t_end": 0.4, "ensemble": 2, "seed": 3}
    )
    gk = green_kubo_moduli(sc, [10.0], every=1)
    info = gk.info["green_kubo"]
    assert info["resolved"] is False and info["t_run"] < 4 * info["tau_1"]
    (w,) = gk.info["warnings"]
    assert "marked unresolved" in w and "tau_1" in w and "run longer" in w
