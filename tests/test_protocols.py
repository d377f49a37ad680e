"""Protocols (femld.protocols): a time-dependent strain held in the run's state and imposed by
the one Simulation, so a driven run checkpoints and resumes bitwise, relaxes to the static
modulus after a step strain, and refuses what it cannot drive before any work."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_rheology import lattice_scene

from femld.api import build_integrator, build_simulation
from femld.errors import ModelError
from femld.networks.periodic import periodic_modulus
from femld.networks.rheology import STRESS_KEY, stress_observable
from femld.protocols import OscillatoryStrain, StepStrain
from femld.recording.checkpoint import CheckpointReporter, load_checkpoint
from femld.reporters.base import Reporter
from femld.scene import IntegratorSpec, RunSpec
from femld.simulation import Interrupted


def _driven(scene, model, protocol, run, dt, reporters=(), theta=0.5):
    stress = stress_observable(model)[0]
    integ = build_integrator(model, IntegratorSpec(type="implicit", dt=dt, theta=theta))
    return build_simulation(
        scene,
        model,
        reporters,
        integrator=integ,
        run=run,
        observe=[],
        extra_observables=[stress],
        protocol=protocol,
    )


class _StopAt(Reporter):
    def __init__(self, step):
        super().__init__(step)
        self.step = step

    def report(self, sim, snap):
        if snap.step == self.step:
            raise KeyboardInterrupt


def test_a_driven_run_checkpointed_and_resumed_repeats_the_uninterrupted_run_bitwise(tmp_path):
    """Oscillatory shear on a thermal periodic Mikado cell (3 members, EA L / kT = 1e6, drag-free
    axial DOFs re-equilibrated at every strain change): interrupted at step 70, resumed from
    the checkpoint of step 50; the end state, its strain and random stream, and every stress
    sample after the checkpoint equal the uninterrupted run's bit for bit."""
    from scenes import small_thermal_cell

    from femld.scene import Scene

    spec = small_thermal_cell()
    sc = Scene.model_validate({"model": spec.model_dump()})
    model = sc.compile()
    assert len(model.fast_axial) > 0
    dt = 2 * math.pi / (100.0 * 40)
    run = RunSpec(t_end=120 * dt, ensemble=3, seed=5)
    drive = OscillatoryStrain(0.0, 1e-3, 100.0)
    # theta = 1: theta = 1/2 (linearised per member) leaves this stiff thermal cell at step 3,
    # driven or not
    ref = _driven(sc, model, drive, run, dt, theta=1.0).run()
    assert ref.summary["params"]["strain"] == drive.value(120 * dt)
    assert "oscillatory shear" in ref.summary["protocol"]
    ck_path = tmp_path / "drive.npz"
    sim = _driven(
        sc,
        model,
        drive,
        run,
        dt,
        [CheckpointReporter(ck_path, 25, scene=sc), _StopAt(70)],
        theta=1.0,
    )
    with pytest.raises(Interrupted):
        sim.run()
    ck = load_checkpoint(ck_path)
    assert ck.step == 50 and ck.params["strain"] == drive.value(50 * dt)
    again = _driven(
        sc, model, drive, run, dt, [CheckpointReporter(ck_path, 25, scene=sc, resume=ck)], theta=1.0
    )
    res = again.run(ck.state())
    np.testing.assert_array_equal(res.state.q, ref.state.q)
    assert res.state.params == ref.state.params
    assert res.state.rng.bit_generator.state == ref.state.rng.bit_generator.state
    np.testing.assert_array_equal(res.samples[STRESS_KEY], ref.samples[STRESS_KEY][50:])


def test_a_step_strain_relaxes_from_the_instantaneous_to_the_static_modulus():
    """Zero temperature, strain step 1e-4 on the jittered periodic lattice: one step of 1e-4
    after the jump the stress is G_inf * step (the exact spectrum's high-frequency limit, the
    affine Born response, 8 % above G_0) within 1e-3; it then decays monotonically to
    G_0 * step (the static modulus) within 1e-3 by t = 60."""
    from femld.networks.periodic import linear_spectrum

    sc = lattice_scene()
    model = sc.compile()
    G0 = periodic_modulus(model)
    G_inf = linear_spectrum(model, [1e8])[0].real
    assert G_inf > 1.05 * G0
    jump = 1e-4
    fast = _driven(sc, model, StepStrain(0.0, jump), RunSpec(t_end=4e-4), 1e-4, theta=1.0).run()
    s = fast.samples[STRESS_KEY][:, 0]
    assert s[0] == pytest.approx(0.0, abs=1e-12)  # t = 0: before the jump
    assert abs(s[1] / (G_inf * jump) - 1) < 1e-3, (s[1] / jump, G_inf)
    slow = _driven(
        sc, model, StepStrain(0.0, jump), RunSpec(t_end=60.0, sample_every=10), 0.05, theta=1.0
    ).run()
    s = slow.samples[STRESS_KEY][1:, 0]
    assert abs(s[-1] / (G0 * jump) - 1) < 1e-3, (s[-1] / jump, G0)
    assert np.all(np.diff(s) <= 1e-12 * G0 * jump), "the relaxation is not monotone"


def test_what_a_protocol_cannot_drive_is_refused_before_any_work():
    from femld.scene import ThermalBath

    sc = lattice_scene(ThermalBath(kT=1e-3, xi=1.0, noise="consistent"))
    model = sc.compile()
    run = RunSpec(t_end=0.01)
    metro = build_integrator(model, IntegratorSpec(type="metropolis", dt=1e-3))
    with pytest.raises(ModelError, match="cannot follow a time-dependent strain.*implicit"):
        build_simulation(sc, model, integrator=metro, run=run, protocol=StepStrain(0, 1e-3))
    from scenes import filament_scene

    from femld.scene import Scene

    for ea in (None, 1e4):  # a filament with no imposed strain, linear or extensible
        fsc = Scene.model_validate(filament_scene(EA=ea, bath=False))
        fm = fsc.compile()
        impl = build_integrator(fm, IntegratorSpec(type="implicit", dt=1e-3))
        with pytest.raises(ModelError, match="needs an imposed strain"):
            build_simulation(fsc, fm, integrator=impl, run=run, protocol=StepStrain(0, 1e-3))
    with pytest.raises(ModelError, match="amplitude"):
        OscillatoryStrain(0.0, 0.0, 1.0)
