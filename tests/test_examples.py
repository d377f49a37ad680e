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
