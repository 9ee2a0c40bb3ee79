"""``fabric demo`` and the ``fabric`` command, end to end on the embedded sample."""

import numpy as np
import pytest
import xarray as xr

import fabric
from fabric.cli import main


def test_demo_writes_archive_analyses_figures_and_summary(tmp_path, capsys):
    # (a stride caution would fail it: fabric's warnings are errors here, pyproject.toml)
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = tmp_path / "demo"
    for name in ("history.nc", "analyses.nc", "summary.txt", "fractions.png", "fractions_increments.png",
                 "rose_normals.png", "fabric.png", "rolling_directions.png", "shear_band.png"):
        assert (out / name).stat().st_size > 1000 or name == "summary.txt", name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    archived = fabric.open_archive(out / "history.nc")
    expected = fabric.decompose(fabric.data.load_sample())
    np.testing.assert_array_equal(archived["rolling_3"].values, expected["rolling_3"].values)
    analyses = xr.open_dataset(out / "analyses.nc")
    np.testing.assert_allclose(analyses["fraction"].sum("motion"), 1.0)
    # the sample has orientations: the increments are read from the two configurations
    over = analyses["fraction_over_increments"]
    assert over.attrs["over"] == "increments between snapshots (from the two configurations)"
    assert over.sizes["interval"] == 19
    np.testing.assert_allclose(over.sum("motion"), 1.0)
    summary = (out / "summary.txt").read_text()
    assert "YADE" in summary and "predominantly rolling" in summary
    assert "  increments between snapshots (from the two configurations): 0.01 over the first, 0.41 on average" \
        in summary
    assert "sliding    band in 5 of 7 snapshots" in summary and "rolling_3  band in 5 of 7 snapshots" in summary
    captured = capsys.readouterr()
    assert "[fabric demo] [#######] done" in captured.err  # the progress lines
    assert "predominantly rolling" in captured.out


def test_the_band_figure_shows_the_band_forming():
    """The demo's ``shear_band.png``: two space-time maps (sliding, Type 3 rolling) of the
    embedded split-bottom sample, 7 snapshots by 40 voxels, each with its band drawn. At rest
    (step 0) and while the rate is still spread over the gap (step 1491, floor slid 0.22 mm:
    test_shear_band) no band; from step 3310 on one band per snapshot, the points drawn at
    the fitted centres and the dashed lines at centre -+ width."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import QuadMesh

    from fabric.analyses.bands import VERDICTS
    from fabric.demo import band_figure

    fig, bands = band_figure()
    maps = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(maps) == 2
    for ax, motion in zip(maps, ("sliding", "rolling_3")):
        band = bands[motion]
        assert band["verdict"].values.tolist() == [VERDICTS.index("no_band")] * 2 + [VERDICTS.index("one_band")] * 5
        mesh = next(c for c in ax.collections if isinstance(c, QuadMesh))
        assert mesh.get_array().size == 7 * 40
        assert ax.get_xlabel() == "floor displacement [mm]" and ax.get_ylabel().endswith("[m]")
        assert motion in ax.get_title().replace("Type 3 rolling", "rolling_3")
        centre, width = band["centre"].values[2:], band["width"].values[2:]
        drawn = [line.get_ydata() for line in ax.get_lines()]
        assert any(np.array_equal(y, centre) for y in drawn)  # the error bars' points
        for edge in (centre - width, centre + width):
            assert any(np.array_equal(y, edge) for y in drawn)
        assert ax.get_legend() is not None
    bars = [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bars == ["local mean |sliding| [m s-1]", "local mean |rolling_3| [m s-1]"]
    plt.close(fig)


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
