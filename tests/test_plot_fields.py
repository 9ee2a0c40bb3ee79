"""``fabric.plot``'s field plots: a space-time map, a 2D map, fabric ellipses, the width chart."""

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.collections import EllipseCollection, QuadMesh

import fabric
import fabric.data
from fabric import plot as fp
from fabric.analyses import fields
from fabric.analyses.field_width import width_scan

UNIT = r".+ \[(-|[^\]]+)\]$"  # "quantity [unit]"


@pytest.fixture(scope="module")
def out():
    return fabric.decompose(fabric.data.load_sample(), motions=["sliding", "rolling_3"])


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _labelled(ax):
    assert ax.get_xlabel() and ax.get_ylabel()
    for label in (ax.get_ylabel(),) + ((ax.get_xlabel(),) if ax.get_xticks().size else ()):
        assert __import__("re").match(UNIT, label), label


def test_space_time_map_of_a_profile_moves_with_the_cell(out):
    f = fields.class_fractions(out, grid=dict(along="y", bins=6, width=1.5e-3, moving=True)).sel(motion="rolling")
    ax = fp.field_spacetime(f)
    mesh = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(mesh) == 1 and mesh[0].get_array().size == f.size
    _labelled(ax)
    assert ax.get_ylabel().endswith("[m]") and ax.figure.axes[1].get_ylabel() == "local fraction of contacts [-]"
    fixed = fp.field_spacetime(f.drop_vars("y_position"))
    assert fixed.get_ylabel() == "position along cell axis y, fraction of the cell [-]"
    with pytest.raises(ValueError, match="profile"):
        fp.field_spacetime(f.isel(time=0))


def test_map_in_the_lab_frame_is_sheared_with_the_cell(out):
    m = fields.number_density(out, along=("x", "y"), bins=4, width=1.5e-3)
    ax = fp.field_map(m, cell=out["cell"], origin=out["origin"])
    _labelled(ax)
    corners = ax.collections[0].get_coordinates()  # (5, 5, 2): lab x, y of the corners
    shear = float(out["cell"].sel(i="x", j="y")[-1])
    np.testing.assert_allclose(corners[0, -1, 0] - corners[0, 0, 0], shear, rtol=1e-12)
    assert fp.field_map(m).get_xlabel().startswith("position along cell axis x")


def test_fabric_ellipses_follow_the_principal_directions(out):
    F = fields.fabric_field(out, along=("x", "y"), bins=3, width=2e-3)
    ax = fp.fabric_ellipses(F, time=-1)
    ell = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    assert len(ell) == 1 and len(ell[0].get_offsets()) == 9
    _labelled(ax)
    one = fp.fabric_ellipses(fields.fabric_field(out, along="y", bins=4, width=2e-3))
    assert len(one.collections[0].get_offsets()) == 4


def test_width_chart_shades_the_plateau(out):
    scan = width_scan(out, fields.number_density, np.geomspace(1.5e-3, 5e-3, 4), along="y", bins=8,
                      tolerance=1.0)
    ax = fp.width_chart(scan)
    assert bool(scan["plateau"].all()) and len(ax.patches) == 1
    _labelled(ax)
    assert ax.figure.axes[1].get_ylabel() == "CPU time of the field [s]"
