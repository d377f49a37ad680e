"""The one thread policy (femld.threads): the rule, and that a run, a static solve and a check
run under it, set by --threads or FEMLD_THREADS; bad settings exit 2 before any work."""

from __future__ import annotations

import os

import pytest
from scenes import filament_scene
from threadpoolctl import threadpool_info

import femld
from femld import threads
from femld.cli import main as femld_cli
from femld.errors import SceneError
from femld.reporters.base import Reporter


def blas_now() -> set[int]:
    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


class Spy(Reporter):
    """Records the BLAS thread count seen inside the run."""

    def __init__(self):
        super().__init__(1)
        self.seen: set[int] = set()

    def report(self, sim, snap) -> None:
        self.seen |= blas_now()


def test_the_rule(monkeypatch):
    monkeypatch.delenv(threads.ENV, raising=False)
    assert threads.blas_threads(10) == 1
    assert threads.blas_threads(threads.SINGLE_THREAD_MAX_DOFS + 1) is None
    assert threads.blas_threads(10, threads=3) == 3
    monkeypatch.setenv(threads.ENV, "2")
    assert threads.blas_threads(10) == 2 and threads.blas_threads(10**6) == 2
    assert threads.blas_threads(10, threads=1) == 1  # the caller's setting wins
    assert "FEMLD_THREADS=2" in threads.policy_line(10)
    for bad in ("0", "-1", "two", "1.5"):
        with pytest.raises(SceneError, match="whole number of threads"):
            threads.parse_threads(bad)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores to tell 1 from 2")
def test_a_run_and_a_static_solve_use_the_policy(monkeypatch):
    if not blas_now():
        pytest.skip("no BLAS library visible to threadpoolctl")
    sc = femld.Scene.model_validate(filament_scene(n=6, dt=2e-9, t_end=2e-8, sample_every=1))
    monkeypatch.delenv(threads.ENV, raising=False)
    spy = Spy()
    femld.run_scene(sc, reporters=[spy])
    assert spy.seen == {1}, "a small model runs on one BLAS thread by default"
    monkeypatch.setenv(threads.ENV, "2")
    spy = Spy()
    femld.run_scene(sc, reporters=[spy])
    assert spy.seen == {2}, "FEMLD_THREADS sets every run"
    import femld.static as static

    seen = set()
    real = static._solve_static

    def spying(*a, **k):
        seen.update(blas_now())
        return real(*a, **k)

    monkeypatch.setattr(static, "_solve_static", spying)
    monkeypatch.setenv(threads.ENV, "1")
    static.solve_static(sc.compile())
    assert seen == {1}


def test_the_command_line_sets_and_checks_it(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(threads.ENV, raising=False)
    p = tmp_path / "s.yaml"
    p.write_text(femld.Scene.model_validate(filament_scene(n=4, dt=1e-8, t_end=1e-7)).to_yaml())
    assert femld_cli(["validate", str(p), "--threads", "2"]) == 0
    assert "BLAS threads: 2 (FEMLD_THREADS=2)" in capsys.readouterr().out
    monkeypatch.delenv(threads.ENV, raising=False)
    assert femld_cli(["validate", str(p)]) == 0
    assert "BLAS threads: 1 (FEMLD_THREADS unset" in capsys.readouterr().out
    assert femld_cli(["run", str(p), "--out", str(tmp_path / "o"), "--threads", "0"]) == 2
    err = capsys.readouterr().err
    assert "--threads = '0'" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists(), "refused before any work"
    monkeypatch.setenv(threads.ENV, "many")
    assert femld_cli(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "FEMLD_THREADS = 'many'" in capsys.readouterr().err


def test_a_sweep_task_carries_the_setting_to_its_worker(monkeypatch):
    """A Dask worker elsewhere does not share this process's environment: the task holds the
    setting, the worker applies it for the task and restores its own after."""
    from femld.sweep import runner

    monkeypatch.setenv(threads.ENV, "7")
    with runner._thread_setting("2"):
        assert os.environ[threads.ENV] == "2"
    assert os.environ[threads.ENV] == "7"
    monkeypatch.delenv(threads.ENV)
    seen = []
    real = femld.simulation.Simulation.run

    def spying(self, *a, **k):
        seen.append(threads.blas_threads(self.model.n_red))
        return real(self, *a, **k)

    monkeypatch.setattr(femld.simulation.Simulation, "run", spying)
    scene = filament_scene(n=4, dt=2e-9, t_end=2e-8, ensemble=2)
    task = {"scene": scene, "seed": 1, "replicas": 1, "first": 0, "count": 1, "index": 0}
    out = runner.run_task({**task, "threads": "3"})
    assert out["error"] is None and seen == [3]
    assert threads.ENV not in os.environ
