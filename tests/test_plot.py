"""``fabric.plot``: every plot renders to PNG with the Agg backend and holds what it should."""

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
    assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 3
    assert ax.get_ylim() == (0, 1)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["rolling", "sliding", "quiescent"]
    assert ax.get_xlabel() == "time [s]"
    _save(ax, tmp_path, "fractions")
    ax2 = fp.fractions_timeseries(rs.fractions(out, increments=True), stacked=False)
    assert len(ax2.lines) == 3 and len(ax2.lines[0].get_xdata()) == out.sizes["time"] - 1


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
