"""Every documented example runs (in a seconds-long smoke setting)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_fig3_example_writes_figure(tmp_path):
    out = tmp_path / "fig3.png"
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "fig3_single_filament.py"),
            "--smoke",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 10_000
    assert "figure written to" in p.stdout


def test_example_scene_validates():
    from femld.cli import main

    assert main(["validate", str(ROOT / "examples" / "fig3_single_filament.yaml")]) == 0


def run_script(*args, timeout=600):
    p = subprocess.run(
        [sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout
    )
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_fig4_example_smoke(tmp_path):
    out = tmp_path / "fig4.png"
    text = run_script(ROOT / "examples" / "fig4_buckling.py", "--smoke", "--out", out)
    assert out.stat().st_size > 10_000 and (tmp_path / "fig4.json").exists()
    assert "3D eps/eps_c0 =  3.00" in text


def test_figA5_example_smoke(tmp_path):
    out = tmp_path / "a5.png"
    text = run_script(ROOT / "examples" / "figA5_axial_drag.py", "--smoke", "--out", out)
    assert out.stat().st_size > 10_000 and "xi_ax/xi = 0.5" in text


def test_accuracy_vs_cost_quick_mode(tmp_path):
    """The accuracy study runs in CI in its quick mode and confirms a +/-1 % setting."""
    csv_path = tmp_path / "acc.csv"
    text = run_script(
        ROOT / "benchmarks" / "accuracy_vs_cost.py",
        "--quick",
        "--csv",
        csv_path,
        "--plot",
        tmp_path / "acc.png",
    )
    # the fastest setting is theta = 1/2 or theta = 1 with exact noise (their costs are within
    # timing noise of each other); either must be one of the exact-stationary implicit steps
    assert "confirmed: implicit theta=0.5" in text or "confirmed: implicit theta=1 exact" in text
    import csv

    rows = list(csv.DictReader(csv_path.open()))
    confirm = [r for r in rows if r["label"].endswith("(confirm)")][0]
    assert float(confirm["err95_rel"]) < 0.0125  # 1 % target, measured with its own SE


NETWORK_EXAMPLES = [
    ("network_fig5_drawing.py", "plate force at gamma"),
    ("network_fig6_force_history.py", "thermal  <F>"),
    ("network_fig7_stress_strain.py", "transitions tau/G0"),
    ("network_fig8_deviation.py", "networks in"),
    ("network_fig9_nonaffinity.py", "Afn thermal"),
    ("network_fig10_materials.py", "of ATP"),
]


def test_network_examples_smoke(tmp_path):
    """Figs. 5-10: every network example runs in its smoke mode and writes its figure."""
    for script, marker in NETWORK_EXAMPLES:
        out = tmp_path / script.replace(".py", ".png")
        text = run_script(ROOT / "examples" / script, "--smoke", "--out", out)
        assert out.stat().st_size > 10_000, script
        assert marker in text and "figure written to" in text, (script, text[-500:])


def test_periodic_networks_example_quick(tmp_path):
    """The README's periodic-cell figures: both panels and the spectrum in --quick mode."""
    text = run_script(ROOT / "examples" / "periodic_networks.py", "--quick", "--out", tmp_path)
    assert "G0 = " in text and "green-kubo" in text and "oscillatory" in text, text[-800:]
    for name in ("periodic_network.png", "periodic_moduli.png"):
        assert (tmp_path / name).stat().st_size > 10_000
