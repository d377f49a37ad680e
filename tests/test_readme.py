"""The README's checked console blocks are what the commands print, so the README cannot drift.

A ``console`` block right after the line ``<!-- checked: tests/test_readme.py ... -->`` is run
command by command (``$ femld ...`` lines; ``source`` lines only set up the shell) in a fresh
folder that sees the repository's ``examples/``, and every output line must match the README's
line exactly, except wall-clock times (``in 1.20 s``) and the available memory, which differ
from machine to machine and run to run.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARK = "<!-- checked: tests/test_readme.py"
VOLATILE = [
    (re.compile(r" in [0-9.]+ s$"), " in <seconds> s"),
    (re.compile(r" of [0-9.]+ [KMGTP]iB available$"), " of <memory> available"),
]


def checked_blocks() -> list[list[tuple[str, list[str]]]]:
    """Each checked block as a list of ``(command, expected output lines)``."""
    lines = (ROOT / "README.md").read_text().splitlines()
    blocks = []
    for i, line in enumerate(lines):
        if not line.startswith(MARK):
            continue
        assert lines[i + 1].strip() == "```console", f"README line {i + 2}: no console block"
        cmds: list[tuple[str, list[str]]] = []
        for body in lines[i + 2 :]:
            if body.strip() == "```":
                break
            if body.startswith("$ "):
                cmds.append((body[2:], []))
            else:
                cmds[-1][1].append(body)
        blocks.append(cmds)
    return blocks


def normalise(text: str) -> str:
    for pat, rep in VOLATILE:
        text = pat.sub(rep, text)
    return text


BLOCKS = checked_blocks()


def test_the_readme_has_checked_blocks():
    assert BLOCKS, "README.md has no checked console block"


@pytest.mark.parametrize("block", range(len(BLOCKS)))
def test_readme_console_block_prints_what_it_shows(block, tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    for cmd, expected in BLOCKS[block]:
        argv = shlex.split(cmd)
        if argv[0] == "source":
            continue
        assert argv[0] == "femld", f"README command {cmd!r}: only femld commands are checked"
        cp = subprocess.run(
            [sys.executable, "-m", "femld.cli", *argv[1:]],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert cp.returncode == 0, f"{cmd}: exit {cp.returncode}\n{cp.stderr}"
        got = [normalise(x) for x in cp.stdout.splitlines()]
        want = [normalise(x) for x in expected]
        assert got == want, f"README output of `{cmd}` is stale; it now prints:\n" + "\n".join(
            cp.stdout.splitlines()
        )
