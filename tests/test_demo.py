"""``fabric demo`` and the ``fabric`` command, end to end on the embedded sample."""

import numpy as np
import pytest
import xarray as xr

import fabric
from fabric.cli import main


def test_demo_writes_archive_analyses_figures_and_summary(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = tmp_path / "demo"
    for name in ("history.nc", "analyses.nc", "summary.txt", "fractions.png", "fractions_increments.png",
                 "rose_normals.png", "fabric.png", "rolling_directions.png"):
        assert (out / name).stat().st_size > 1000 or name == "summary.txt", name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    archived = fabric.open_archive(out / "history.nc")
    expected = fabric.decompose(fabric.data.load_sample())
    np.testing.assert_array_equal(archived["rolling_3"].values, expected["rolling_3"].values)
    analyses = xr.open_dataset(out / "analyses.nc")
    np.testing.assert_allclose(analyses["fraction"].sum("motion"), 1.0)
    summary = (out / "summary.txt").read_text()
    assert "YADE" in summary and "predominantly rolling" in summary
    captured = capsys.readouterr()
    assert "[fabric demo] [######] done" in captured.err  # the progress lines
    assert "predominantly rolling" in captured.out


def test_version_and_usage(capsys):
    """In this process: the commands in a new one are run by test_convert (the console
    script) and test_pipeline's kill tests (``python -m fabric.cli``)."""
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"granular-fabric {fabric.__version__}"
    assert main([]) == 2  # no command: a short usage on stderr, nothing on stdout
    out = capsys.readouterr()
    assert "demo" in out.err and out.out == ""
