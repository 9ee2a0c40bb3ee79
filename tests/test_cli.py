"""The command line's conventions (issue 15 item 5): usage on stderr, flags named in errors,
one option name for LAMMPS and LIGGGHTS, progress only on a terminal (checked through a
real pseudo-terminal, os.openpty), monotonic timers; and the attributes it writes."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fabric
from fabric.cautions import SparseIncrementsWarning
from fabric.cli import main
from fabric.cli.words import in_flags
from fabric.io.damage import SKIP_HINT
from fabric.pipeline import summary_dataset

from . import interrupt_reader

DATA = Path(__file__).parent / "data"
SERIES = DATA / "lammps" / "series"
ROOT = Path(__file__).parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as info:
        main([*argv, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_no_command_prints_a_short_usage_on_stderr(capsys):
    assert main([]) == 2  # (python -m fabric: the terminal test below runs it)
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert lines[0].startswith("usage: fabric") and len(lines) <= 3  # a usage, not the whole help
    assert "a COMMAND is required: demo, convert, decompose, summarize" in err


def test_help_says_what_the_options_are(capsys):
    lammps = _help(capsys, "convert", "lammps")
    liggghts = _help(capsys, "convert", "liggghts")
    assert "--keywords KEY,KEY,..." in lammps and "--keywords KEY,KEY,..." in liggghts  # one name for both
    assert "--columns" not in lammps  # the deprecated spelling still parses, unshown
    log_help = re.search(r"--log LOG\s+(.*?)\n  --", liggghts, re.S).group(1)
    assert "log.lammps" not in log_help and "log.liggghts" in log_help
    for argv in (("decompose",), ("summarize",)):
        text = _help(capsys, *argv)
        assert "--scheduler ADDRESS|threads|processes|synchronous" in text
        assert "--progress, --no-progress" in text
    assert "--progress, --no-progress" in lammps and "--progress, --no-progress" in _help(capsys, "pack")


def test_the_old_columns_flag_still_works_and_says_it_goes(capsys):
    from fabric.cli import build_parser

    args = build_parser().parse_args(["convert", "lammps", "--atoms", "a", "--contacts", "b", "--columns", "x,y"])
    assert args.keywords == ["x", "y"]
    assert "--columns is deprecated and goes in the next release: use --keywords" in capsys.readouterr().err


def test_errors_name_the_flags_not_the_keyword_arguments(capsys):
    keywords = "patom1,patom2,dist,force,fx,fy,fz,p1,p2,p3,p4,p5,p6,p7,p8,p9,p10"  # 17 of the 19 columns
    rc = main(["convert", "lammps", "--atoms", str(SERIES / "atoms_0.dump.gz"), "--contacts",
               str(SERIES / "pairs_0.dump.gz"), "--keywords", keywords, "--dt", "2e-6", "-o", "unused.nc",
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1 and "--keywords gives 17 keywords" in err and "columns=" not in err
    names = {"skip_bad": "--skip-bad", "dt": "--dt", "time_origin": "--time-origin", "strict": "--strict"}
    assert in_flags(SKIP_HINT, names).startswith("--skip-bad skips a damaged snapshot")
    assert in_flags("give the timestep dt= (fabric convert --dt) and time_origin= (--time-origin)", names) == \
        "give the timestep --dt and --time-origin"
    assert in_flags("but dt=1e-05 was given; cell_rate= is not a flag", names) == \
        "but --dt 1e-05 was given; cell_rate= is not a flag"


@pytest.fixture(scope="module")
def blocks(tmp_path_factory):
    """The sample in an archive of 4-snapshot chunks: fabric decompose computes it in 5 blocks."""
    path = tmp_path_factory.mktemp("cli") / "sample.nc"
    fabric.io.to_archive(fabric.data.load_sample(), path, chunks={"time": 4})
    return path


def test_progress_in_a_file_is_lines_and_only_when_asked(blocks, tmp_path, capsys):
    assert main(["decompose", str(blocks), "-o", str(tmp_path / "a.nc"), "--motions", "sliding"]) == 0
    err = capsys.readouterr().err  # captured: not a terminal
    assert "block" not in err and "\r" not in err and "wrote" in err  # no progress, the closing line
    assert main(["decompose", str(blocks), "-o", str(tmp_path / "b.nc"), "--motions", "sliding", "--progress"]) == 0
    err = capsys.readouterr().err
    lines = re.findall(r"fabric decompose: block (\d)/5 computed \((\d+\.\d) s\)", err)
    assert "\r" not in err and [int(k) for k, _ in lines] == [1, 2, 3, 4, 5]
    seconds = [float(s) for _, s in lines]
    assert seconds == sorted(seconds)  # one clock for the run
    assert main(["decompose", str(blocks), "-o", str(tmp_path / "c.nc"), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_progress_on_a_terminal_is_one_bar_that_never_goes_back(blocks, tmp_path):
    """Through a real pseudo-terminal: stderr is a tty, so the default is a bar."""
    leader, follower = os.openpty()
    argv = [sys.executable, "-m", "fabric", "decompose", str(blocks), "-o", str(tmp_path / "t.nc"),
            "--motions", "sliding", "rolling_3"]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=follower, env=ENV)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    assert proc.wait(timeout=300) == 0
    text = b"".join(chunks).decode()
    draws = re.findall(r"\r\[([# ]{30})\] \| +(\d+)% \| fabric decompose: block (\d)/5 \| +([\d.]+) ?(s|ms)", text)
    assert draws and "computed (" not in text  # a bar, not the lines of a file
    percent = [int(p) for _, p, _, _, _ in draws]
    seconds = [float(t) / (1000 if unit == "ms" else 1) for _, _, _, t, unit in draws]
    assert percent == sorted(percent) and percent[-1] == 100
    assert seconds == sorted(seconds)  # the timer never jumps back at a block


def test_source_names_the_engine_once_and_increment_steps_stay_integers(tmp_path):
    ds = fabric.io.read_lammps(SERIES / "atoms_0.dump.gz", SERIES / "pairs_0.dump.gz", dt=2e-6,
                               log=DATA / "lammps" / "log.lammps.gz")
    assert ds.attrs["engine_version"] == "29 Sep 2021 - Update 2"
    fabric.io.to_archive(ds, tmp_path / "one.nc")
    with fabric.open_archive(tmp_path / "one.nc") as back:
        assert back.attrs["source"] == "LAMMPS 29 Sep 2021 - Update 2"
    sample = fabric.data.load_sample().isel(time=slice(0, 4))
    with pytest.warns(SparseIncrementsWarning):  # the sample's snapshots are 508 steps apart
        summary = summary_dataset(fabric.decompose(sample, ["sliding", "rolling_3"]), increments="rates")
    assert "step" not in summary.coords
    np.testing.assert_array_equal(summary["step_start"], sample["step"][:-1])
    np.testing.assert_array_equal(summary["step_end"], sample["step"][1:])
    assert summary["step_start"].dtype == sample["step"].dtype == np.int64


def test_an_interrupted_conversion_says_what_the_archive_holds(tmp_path, capsys, monkeypatch):
    """Ctrl-C at the 4th block of 3 snapshots, checkpoints every 6: the archive holds 6, and says so."""
    interrupt_reader(monkeypatch, "yade", at_block=4)
    out = tmp_path / "cut.nc"
    rc = main(["convert", "yade", "--snapshots", str(DATA / "yade" / "dense" / "*.npz"), "-o", str(out),
               "--block", "3", "--checkpoint", "6", "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 130 and f"fabric convert: interrupted; {out} holds 6 snapshots (the last checkpoint)" in err
    assert "run the same command with --append to resume" in err
