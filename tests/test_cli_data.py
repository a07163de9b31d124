"""`snn-deploy data ...` from the command line: outputs and one-line errors."""

import subprocess
import sys

import pytest

from dvs_sim.carla_seed import default_root
from toolchain.cli import main


def cli(*args):
    return subprocess.run([sys.executable, "-m", "toolchain", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_only_working_commands():
    out = cli("--help")
    assert out.returncode == 0 and "data" in out.stdout
    sub = cli("data", "generate", "--help")
    assert sub.returncode == 0 and "--samples" in sub.stdout


def test_generate_show_stats_round_trip(tmp_path, capsys):
    path = tmp_path / "d.h5"
    assert main(["data", "generate", "--h5", str(path), "--samples", "9", "--seed", "1", "--width", "64",
                 "--height", "48", "--subframes", "2", "--workers", "1"]) == 0
    assert main(["data", "show", str(path), "--index", "1", "--png", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["data", "stats", str(path), "--json", str(tmp_path / "s.json")]) == 0
    assert "train" in capsys.readouterr().out
    # Refuses to overwrite without --force.
    assert main(["data", "generate", "--h5", str(path), "--samples", "3"]) == 1


@pytest.mark.parametrize("args, message", [
    (["data", "generate", "--h5", "PLAINFILE/x.h5", "--samples", "3"], "cannot create its folder"),
    (["data", "generate", "--h5", "OUT", "--samples", "0"], "samples must be >= 1"),
    (["data", "generate", "--h5", "OUT", "--samples", "3", "--weathers", "Mars"], "unknown weather"),
    (["data", "stats", "MISSING.h5"], "not found"),
    pytest.param(["data", "show", "carla-seed", "--index", "999", "--png", "OUT.png"], "out of range",
                 marks=pytest.mark.skipif(not default_root().is_dir(), reason="shared/carla_seed not present")),
])
def test_bad_input_gives_one_line_error_and_nonzero_exit(tmp_path, args, message):
    (tmp_path / "plain").write_text("not a folder")
    args = [a.replace("OUT", str(tmp_path / "out")).replace("MISSING", str(tmp_path / "missing"))
            .replace("PLAINFILE", str(tmp_path / "plain")) for a in args]
    out = cli(*args)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], out.stderr
