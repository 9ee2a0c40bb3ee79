"""``fabric.plot``: every plot renders to PNG with the Agg backend and holds what it should."""

import re
import subprocess
import sys

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.collections import PathCollection, PolyCollection, QuadMesh

import fabric
import fabric.data
from fabric import plot as fp
from fabric.analyses import directions as dr
from fabric.analyses import rolling_sliding as rs
from fabric.cautions import SparseIncrementsWarning
from fabric.synthetic import random_contacts


@pytest.fixture(scope="module")
def out():
    return fabric.decompose(fabric.data.load_sample())


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _save(ax, tmp_path, name):
    path = tmp_path / f"{name}.png"
    ax.figure.savefig(path, dpi=50)
    assert path.stat().st_size > 1000
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_import_fabric_does_not_import_matplotlib():
    code = "import sys, fabric, fabric.plot; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_rose_of_normals_and_rolling(out, tmp_path):
    ax = fp.rose_normals(out, bins=24)
    assert ax.name == "polar" and len(ax.patches) == 24
    heights = np.array([p.get_height() for p in ax.patches])
    np.testing.assert_allclose(heights.sum(), 1.0)
    np.testing.assert_allclose(heights, np.roll(heights, 12))  # axial: symmetric
    assert ax.get_title() == "contact normals"
    _save(ax, tmp_path, "rose_normals")
    _fig, given = plt.subplots(subplot_kw={"projection": "polar"})
    ax2 = fp.rose_rolling(out, "rolling_1", ax=given, bins=18, time=3)
    assert ax2 is given and len(ax2.patches) == 18
    _save(ax2, tmp_path, "rose_rolling")
    with pytest.raises(ValueError, match="polar"):
        fp.rose(out["normal"], ax=plt.subplots()[1])


def test_rose_2d():
    o = fabric.decompose(random_contacts(2, 30, planar=True, seed=1))
    ax = fp.rose_rolling(o, bins=8)
    assert len(ax.patches) == 8


@pytest.mark.parametrize("axial", [True, False])
def test_lambert(out, tmp_path, axial):
    ax = fp.lambert(out["normal"].where(out["active"]), axial=axial, points=True, n_polar=5, n_azimuth=12)
    meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 1 and meshes[0].get_array().size == 60
    assert sum(isinstance(c, PathCollection) for c in ax.collections) == 1
    assert ax.get_ylim()[1] == pytest.approx(np.sqrt(2) if axial else 2.0)
    # density relative to uniform: its cell mean is 1
    np.testing.assert_allclose(meshes[0].get_array().mean(), 1.0)
    _save(ax, tmp_path, f"lambert_{axial}")
    with pytest.raises(ValueError, match="3D"):
        fp.lambert(random_contacts(1, 5, planar=True)["normal"])


def test_fractions_timeseries(out, tmp_path):
    f = rs.fractions(out)
    ax = fp.fractions_timeseries(f)
    # quiescent is at most 0.3 % here: not drawn, and said so, instead of an empty legend entry
    assert float(f.sel(motion="quiescent").max()) < 0.005
    assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 2
    assert ax.get_ylim() == (0, 1)
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["predominantly rolling", "predominantly sliding"]
    assert legend.get_title().get_text() == "quiescent (both below the threshold): at most 0.3%, not drawn"
    assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "fraction of contacts [-]"
    _save(ax, tmp_path, "fractions")
    drawn = fp.fractions_timeseries(f.where(f["motion"] != "quiescent", 0.1))  # visible: drawn and listed
    assert len(drawn.get_legend().get_texts()) == 3 and drawn.get_legend().get_title().get_text() == ""
    inc = rs.fractions(out, increments=True)  # configuration increments: the sample has orientations
    ax2 = fp.fractions_timeseries(inc, stacked=False)
    visible = int((inc.max("time") >= 0.005).sum())  # quiescent reaches 0.54 % in one interval: drawn
    assert len(ax2.lines) == visible == 3 and len(ax2.lines[0].get_xdata()) == out.sizes["time"] - 1
    with pytest.raises(ValueError, match="'unlabelled' has no long_name and units"):
        fp.fractions_timeseries(f.assign_coords(unlabelled=("time", np.arange(f.sizes["time"]))), x="unlabelled")


def test_anisotropy_timeseries(out, tmp_path):
    t = dr.orientation_tensor(dr.rolling_direction(out))
    ax = fp.anisotropy_timeseries(t, title="rolling")
    assert len(ax.lines) == 4 and ax.get_title() == "rolling"
    lam = fabric.analyses.eigh(t)["eigenvalue"].values
    np.testing.assert_allclose(ax.lines[3].get_ydata(), lam[:, 0] - lam[:, -1])
    _save(ax, tmp_path, "anisotropy")


def test_ratio_timeseries(out, tmp_path):
    d = rs.ratio_distribution(out, bins=np.logspace(-2, 2, 9))
    ax = fp.ratio_timeseries(d)
    meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 1 and meshes[0].get_array().shape == (8, out.sizes["time"])
    assert ax.get_yscale() == "log"
    _save(ax, tmp_path, "ratio")


# ------------------------------------------------------------------ labels a reviewer accepts
_UNIT = re.compile(r"\[[^\]]+\]")


def _words(text: str) -> str:
    """``text`` without its math (``$\\lambda_1$``): what must read as words."""
    return re.sub(r"\$[^$]*\$", "", text)


def _check_figure(fig, name, titled=True):
    """Every axis with a quantity and a unit, titles (``titled``: required) and legends in
    words, no empty legend entry."""
    texts = []
    for ax in fig.axes:
        title, xlabel, ylabel = ax.get_title(), ax.get_xlabel(), ax.get_ylabel()
        texts += [title, xlabel, ylabel]
        colorbar = ax.get_label() == "<colorbar>"
        if colorbar:
            assert _UNIT.search(ylabel), (name, "colorbar", ylabel)
            continue
        assert title or not titled, (name, "no title")
        if ax.name == "polar":  # the angle and the radial quantity are both stated, with units
            assert "[°]" in xlabel, (name, xlabel)
            has_colorbar = any(a.get_label() == "<colorbar>" for a in fig.axes)
            assert "radius:" in xlabel or has_colorbar, (name, "no radial quantity", xlabel)
        else:
            assert _UNIT.search(xlabel) and _UNIT.search(ylabel), (name, xlabel, ylabel)
        legend = ax.get_legend()
        if legend is not None:
            entries = [t.get_text() for t in legend.get_texts()]
            assert all(entries), (name, "empty legend entry", entries)
            texts += entries + [legend.get_title().get_text()]
    for text in texts:
        assert "_" not in _words(text), (name, "a variable name in", text)


@pytest.fixture(scope="module")
def demo_figures(out):
    """The figures of ``fabric demo``, as it draws them (``fabric.demo.draw``)."""
    from fabric import demo
    from fabric.analyses import tensors

    motions = out.assign_coords(shear_strain=demo.shear_strain(out))
    increments = rs.fractions(motions, rolling="rolling_3", increments=True)  # the sample's orientations
    rolling_dirs = dr.rolling_direction(motions, "rolling_3")
    return demo.draw(motions, rs.fractions(motions, rolling="rolling_3"), increments,
                     tensors.fabric_tensor(motions, kind="normal"), rolling_dirs)


def test_demo_figures_have_labels_units_and_words(demo_figures):
    assert set(demo_figures) == {"fractions.png", "fractions_increments.png", "rose_normals.png", "fabric.png",
                                 "rolling_directions.png"}
    for name, fig in demo_figures.items():
        _check_figure(fig, name)
    # the sibling fraction plots share their x axis: the cell's shear strain over the same range
    a, b = (demo_figures[n].axes[0] for n in ("fractions.png", "fractions_increments.png"))
    assert a.get_xlabel() == b.get_xlabel() == "shear strain of the cell [-]"
    assert a.get_xlim() == b.get_xlim() and a.get_xlim()[1] == pytest.approx(0.0402, abs=1e-3)
    increments_x = b.collections[0].get_paths()[0].vertices[:, 0]
    assert increments_x.min() > 0.0 and increments_x.max() < a.get_xlim()[1]  # at the intervals' midpoints
    assert ("from the two configurations: positions and orientations; snapshots 508 steps apart" in b.get_title()
            and "caution" not in b.get_title())
    rose = demo_figures["rose_normals.png"].axes[0]
    assert "radius: fraction of contacts per 10° sector [-]" in rose.get_xlabel()
    assert "3D directions projected onto the x-y plane" in rose.get_xlabel()
    heights = np.array([p.get_height() for p in rose.patches])
    angles = np.array([p.get_x() + p.get_width() / 2 for p in rose.patches])
    # the radial tick labels run along the shortest bar, not across the others
    assert rose.get_rlabel_position() % 360 == pytest.approx(np.degrees(angles[np.argmin(heights)]) % 360)
    lam = demo_figures["rolling_directions.png"].axes[0]
    assert "dashed circle: the equator z = 0; inside z > 0, outside z < 0" in lam.get_xlabel()


def test_demo_increments_title_cautions_integrated_rates_only(out):
    """Given increments integrated from the rates (the sample's snapshots are 508 steps apart),
    the demo's increments figure says so and cautions; configuration increments need none."""
    from fabric import demo
    from fabric.analyses import tensors

    motions = out.isel(time=slice(0, 4)).assign_coords(shear_strain=demo.shear_strain(out.isel(time=slice(0, 4))))
    with pytest.warns(SparseIncrementsWarning):
        rates = rs.fractions(motions, rolling="rolling_3", increments="rates")
    figures = demo.draw(motions, rs.fractions(motions, rolling="rolling_3"), rates,
                        tensors.fabric_tensor(motions, kind="normal"), dr.rolling_direction(motions, "rolling_3"))
    title = figures["fractions_increments.png"].axes[0].get_title()
    assert "(integrated rates, snapshots 508 steps apart; caution: the stride study supports at most 4 steps)" in title


def test_every_plot_function_labels_its_axes(out):
    t = dr.orientation_tensor(dr.rolling_direction(out))
    drawn = {
        "rose_normals": fp.rose_normals(out),
        "rose_rolling": fp.rose_rolling(out),
        "rose_2d": fp.rose_rolling(fabric.decompose(random_contacts(2, 30, planar=True, seed=1)), bins=8),
        "lambert_axial": fp.lambert(out["normal"].where(out["active"])),
        "lambert_directed": fp.lambert(dr.rolling_direction(out), axial=False, title="rolling directions"),
        "fractions": fp.fractions_timeseries(rs.fractions(out)),
        "anisotropy": fp.anisotropy_timeseries(t, title="rolling directions"),
        "ratio": fp.ratio_timeseries(rs.ratio_distribution(out), title="ratio of rolling to sliding"),
    }
    for name, ax in drawn.items():
        _check_figure(ax.figure, name, titled=False)  # a title is the caller's; the defaults are words
    assert "projected" not in drawn["rose_2d"].get_xlabel()  # 2D: nothing projected
