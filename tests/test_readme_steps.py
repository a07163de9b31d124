"""The README's step-by-step commands run in order as written, at a tiny size, and end in a report."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
# The sizes the README gives, and the tiny ones this test runs instead (nothing else changes).
TINY = {"--samples 1000": "--samples 12", "--epochs 15": "--epochs 1", "--grid-epochs 5": "--grid-epochs 1",
        "--channels 32": "--channels 4", "--channels 16": "--channels 4", "--hidden 128": "--hidden 16",
        "--downsample 4": "--downsample 8"}


def readme_steps() -> list[str]:
    text = README.read_text()
    section = text.split("## The command line, step by step", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_every_size_the_test_shrinks_is_in_the_readme():
    steps = "\n".join(readme_steps())
    assert all(size in steps for size in TINY)


@pytest.mark.slow
def test_readme_steps_run_in_order_and_give_a_report(tmp_path):
    lines = []
    for line in readme_steps():
        for size, tiny in TINY.items():
            line = line.replace(size, tiny)
        lines.append(line)
    # The README's $S is the installed script; here the same CLI through this interpreter.
    lines[0] = f'S="{sys.executable} -m toolchain"'
    assert lines[1].startswith("R=")
    script = "set -euo pipefail\n" + "\n".join(lines) + "\n"
    env = dict(os.environ, PYTHONPATH=str(README.parent))
    done = subprocess.run(["bash", "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "runs" / "steps"
    report = (run / "report" / "report.md").read_text()
    assert "## Summary: model x platform" in report and "Loihi (davies2018)" in report
    assert (run / "report" / "report.html").is_file()
