"""``fabric.io.to_vtk`` / ``fabric export-vtk``: files read back by VTK's own XML reader.

The reader is VTK's ``vtkXMLUnstructuredGridReader`` (what ParaView uses), independent of the
writer (meshio); the ``.pvd`` collections are parsed with ``xml.etree`` (VTK's Python wheel
has no ``.pvd`` reader: it is ParaView's), and by ParaView itself where ``pvbatch`` is installed. Data: the embedded YADE history (3D periodic
simple shear), its archive opened lazily, the YADE walls and clumps fixtures and a planar LAMMPS
snapshot (the real series' step 0 with the out-of-plane columns zeroed, as a 2D run writes).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from vtkmodules import vtkIOXML as vtk_xml
from vtkmodules.util.numpy_support import vtk_to_numpy

import fabric
from fabric.analyses import rolling_sliding
from fabric.cli import main
from fabric.data import load_sample
from fabric.io import read_lammps, read_yade, to_archive, to_vtk
from fabric.io.vtk import ExportError

from .test_io_lammps import LMP, TIME, _flattened

HERE = Path(__file__).parent


def read_vtu(path) -> dict:
    """Points, line/vertex connectivity, point and cell data of a .vtu, through VTK."""
    reader = vtk_xml.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()

    def arrays(data):
        return {data.GetArrayName(k): vtk_to_numpy(data.GetArray(k)) for k in range(data.GetNumberOfArrays())}

    cells = grid.GetCells()
    return {
        "n_points": grid.GetNumberOfPoints(),
        "n_cells": grid.GetNumberOfCells(),
        "points": vtk_to_numpy(grid.GetPoints().GetData()) if grid.GetNumberOfPoints() else np.zeros((0, 3)),
        "connectivity": vtk_to_numpy(cells.GetConnectivityArray()),
        "types": {grid.GetCellType(k) for k in range(grid.GetNumberOfCells())},
        "point": arrays(grid.GetPointData()),
        "cell": arrays(grid.GetCellData()),
    }


def read_pvd(path) -> list[tuple[float, Path]]:
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), Path(path).parent / d.get("file")) for d in root.iter("DataSet")]


@pytest.fixture(scope="module")
def motions():
    """The embedded history, decomposed (what ``fabric demo`` archives)."""
    return fabric.decompose(load_sample())


@pytest.fixture(scope="module")
def demo_archive(motions, tmp_path_factory):
    path = tmp_path_factory.mktemp("vtk") / "history.nc"
    to_archive(motions, path, mode="w")
    return path


@pytest.fixture(scope="module")
def demo_export(demo_archive, tmp_path_factory):
    """``fabric export-vtk`` of the demo archive (lazy, streamed)."""
    out = tmp_path_factory.mktemp("vtk") / "export"
    assert main(["export-vtk", str(demo_archive), str(out)]) == 0
    return out


def test_demo_archive_counts_values_and_times(motions, demo_export):
    ds = motions
    classes = rolling_sliding.classify(ds, rolling="rolling_3").values
    particles, contacts = read_pvd(demo_export / "particles.pvd"), read_pvd(demo_export / "contacts.pvd")
    assert [t for t, _ in particles] == [t for t, _ in contacts] == ds["time"].values.tolist()  # bit for bit
    for t, ((_, pfile), (_, cfile)) in enumerate(zip(particles, contacts)):
        grains = read_vtu(pfile)
        assert grains["n_points"] == grains["n_cells"] == ds.sizes["particle"] == 150
        assert grains["types"] == {1}  # VTK_VERTEX
        np.testing.assert_array_equal(grains["points"], ds["position"].values[t])
        np.testing.assert_array_equal(grains["point"]["id"], ds["particle"].values)
        for name in ("radius", "velocity", "spin"):
            np.testing.assert_array_equal(grains["point"][name], ds[name].values[t])
        lines = read_vtu(cfile)
        on = ds["active"].values[t]
        assert lines["n_cells"] == on.sum() and lines["n_points"] == 2 * on.sum()
        assert lines["types"] == {3}  # VTK_LINE
        cell = lines["cell"]
        np.testing.assert_array_equal(cell["p"], ds["p"].values[on])
        np.testing.assert_array_equal(cell["q"], ds["q"].values[on])
        np.testing.assert_array_equal(cell["motion_class"], classes[t, on])
        for name in ("sliding", "rolling_3", "twisting", "force_normal", "normal", "overlap"):
            np.testing.assert_array_equal(cell[name], ds[name].values[t, on])
        # every contact variable of the dataset is there, and each line starts at p's centre
        assert {n for n, v in ds.data_vars.items() if "contact" in v.dims} - {"active"} <= set(cell)
        start = lines["points"][lines["connectivity"].reshape(-1, 2)[:, 0]]
        position = ds["position"].values[t]
        np.testing.assert_array_equal(start, position[np.searchsorted(ds["particle"].values, cell["p"])])
    assert {c.name for c in demo_export.iterdir()} == (
        {f"{s}_{t:06d}.vtu" for s in ("particles", "contacts") for t in range(20)} | {"particles.pvd", "contacts.pvd"})


def test_boundary_contact_ends_at_q_image_not_at_q(motions, demo_export):
    """A contact across the periodic boundary: the line ends at x^q + H k, a cell away from x^q."""
    ds, t = motions, 7
    lines = read_vtu(demo_export / f"contacts_{t:06d}.vtu")
    on = ds["active"].values[t]
    image = ds["image"].values[t, on]
    across = np.abs(image).sum(axis=1) > 0
    assert across.sum() > 50  # 96-118 boundary contacts a snapshot (fixtures/README.md)
    end = lines["points"][lines["connectivity"].reshape(-1, 2)[:, 1]]
    ids = ds["particle"].values
    x_q = ds["position"].values[t][np.searchsorted(ids, ds["q"].values[on])]
    q_image = x_q + np.einsum("nij,nj->ni", np.broadcast_to(ds["cell"].values[t], (on.sum(), 3, 3)), image)
    np.testing.assert_allclose(end, q_image, rtol=0, atol=1e-15)
    side = ds["cell"].values[t, 1, 1]
    assert (np.linalg.norm(end - x_q, axis=1)[across] > 0.5 * side).all()
    # and the line is the contact's branch: the centre distance, R^p + R^q - overlap
    length = np.linalg.norm(end - lines["points"][:on.sum()], axis=1)
    np.testing.assert_allclose(length, ds["radius_p"].values[t, on] + ds["radius_q"].values[t, on]
                               - ds["overlap"].values[t, on], rtol=1e-12)


def test_lazy_and_eager_exports_are_identical(motions, demo_archive, demo_export, tmp_path):
    """The numpy-backed dataset gives the same files' content as the streamed archive."""
    to_vtk(motions, tmp_path, time=slice(motions.time.values[3], motions.time.values[12]), stride=4)
    eager = read_pvd(tmp_path / "contacts.pvd")
    assert [t for t, _ in eager] == motions.time.values[3:13:4].tolist()
    assert [f.name for _, f in eager] == ["contacts_000003.vtu", "contacts_000007.vtu", "contacts_000011.vtu"]
    for series in ("particles", "contacts"):
        for _, path in read_pvd(tmp_path / f"{series}.pvd"):
            a, b = read_vtu(path), read_vtu(demo_export / path.name)
            np.testing.assert_array_equal(a["points"], b["points"])
            assert a["point"].keys() == b["point"].keys() and a["cell"].keys() == b["cell"].keys()
            for kind in ("point", "cell"):
                for name in a[kind]:
                    np.testing.assert_array_equal(a[kind][name], b[kind][name], err_msg=name)


STREAMED = """
import json, sys
import dask
from fabric.io import open_archive, to_vtk

lazy = open_archive(sys.argv[1], chunks={"time": 4})
sources = {v.data.name for v in lazy.variables.values() if v.chunks and v.dims[0] == "time"}
touched = []  # per computation: the time chunks of archive variables in its (culled) graph

def scheduler(dsk, keys, **kwargs):
    graph = dict(dsk.__dask_graph__() if hasattr(dsk, "__dask_graph__") else dsk)
    chunks = {k[1] for k in graph if isinstance(k, tuple) and k[0] in sources}
    if chunks:
        touched.append(sorted(chunks))
    return dask.get(dsk, keys, **kwargs)

try:
    with dask.config.set(scheduler=scheduler):
        to_vtk(lazy, sys.argv[2], stride=3)
finally:
    lazy.close()
print(json.dumps(touched))
"""


def test_archive_is_streamed_one_time_chunk_at_a_time(demo_archive, tmp_path):
    """Each dask computation of the export reads one time chunk of the archive, each chunk once,
    so memory stays at a chunk whatever the history's length. Run in a new process, as a user
    runs it: in one clean-clone CI run (session 4), with the whole suite before it in the same
    process, the first computation's graph held all five chunks; alone, or after the tests
    next to it, it never did (docs/STATUS.md: to find what state an earlier test leaves)."""
    import json
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", STREAMED, str(demo_archive), str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(read_pvd(tmp_path / "contacts.pvd")) == 7
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [[0], [1], [2], [3], [4]]  # snapshots 0, 3, ..., 18


def test_planar_lammps_snapshot(tmp_path):
    """2D: points at z = 0, vectors padded with a zero z, the scalar z spin kept scalar."""
    atoms = _flattened(LMP / "series" / "atoms_0.dump.gz", tmp_path / "atoms_0.dump")
    ds = read_lammps(atoms, LMP / "series" / "pairs_0.dump.gz", planar=True, **TIME)
    assert ds.sizes["i"] == 2 and ds["spin"].dims == ("time", "particle")
    to_vtk(ds, tmp_path / "out")
    (t, pfile), = read_pvd(tmp_path / "out" / "particles.pvd")
    (_, cfile), = read_pvd(tmp_path / "out" / "contacts.pvd")
    assert t == float(ds["time"][0])
    grains, lines = read_vtu(pfile), read_vtu(cfile)
    assert grains["n_points"] == ds.sizes["particle"]
    np.testing.assert_array_equal(grains["points"][:, :2], ds["position"].values[0])
    assert (grains["points"][:, 2] == 0).all()
    assert grains["point"]["velocity"].shape == (ds.sizes["particle"], 3)
    np.testing.assert_array_equal(grains["point"]["velocity"][:, :2], ds["velocity"].values[0])
    assert (grains["point"]["velocity"][:, 2] == 0).all()
    np.testing.assert_array_equal(grains["point"]["spin"], ds["spin"].values[0])  # scalar z rate
    on = ds["active"].values[0]
    assert lines["n_cells"] == on.sum() > 100
    assert "rolling_1" in lines["cell"] and lines["cell"]["rolling_1"].ndim == 1  # decomposed, scalar in 2D
    assert "twisting" not in lines["cell"] and "motion_class" in lines["cell"]
    np.testing.assert_array_equal(lines["cell"]["torque_rolling"], ds["torque_rolling"].values[0, on])
    assert (lines["points"][:, 2] == 0).all()
    # periodic: the lines of boundary contacts end at q's image (the engine's own p10-p12 branch)
    end = lines["points"][lines["connectivity"].reshape(-1, 2)[:, 1]]
    image = ds["image"].values[0, on]
    x_q = ds["position"].values[0][np.searchsorted(ds["particle"].values, ds["q"].values[on])]
    q_image = x_q + image @ ds["cell"].values[0].T
    assert (np.abs(image).sum(axis=1) > 0).sum() > 10
    side = np.abs(ds["cell"].values[0]).max()  # p10-p12 and positions agree to the dumps' 10 digits
    np.testing.assert_allclose(end[:, :2], q_image, rtol=0, atol=1e-8 * side)
    across = np.abs(image).sum(axis=1) > 0
    assert (np.linalg.norm(end[:, :2] - x_q, axis=1)[across] > 0.3 * side).all()


def test_wall_contacts_end_at_their_contact_point(tmp_path):
    ds = read_yade(str(HERE / "data" / "yade" / "walls" / "walls_*.npz"), arms="contact_point")
    to_vtk(ds, tmp_path, stride=5)
    files = read_pvd(tmp_path / "contacts.pvd")
    assert [t for t, _ in files] == ds["time"].values[::5].tolist()
    for k, (_, path) in enumerate(files):
        t = 5 * k
        lines = read_vtu(path)
        on = ds["active"].values[t]
        wall = ds["q_is_wall"].values[on]
        assert lines["n_cells"] == on.sum() and wall.any() and (~wall).any()
        np.testing.assert_array_equal(lines["cell"]["q_is_wall"], wall)
        end = lines["points"][lines["connectivity"].reshape(-1, 2)[:, 1]]
        np.testing.assert_allclose(end[wall], ds["contact_point"].values[t, on][wall], rtol=1e-14, atol=1e-18)


def test_bad_input_names_the_variable(motions, tmp_path, capsys, demo_archive):
    small = motions.isel(time=slice(0, 2))
    with pytest.raises(ExportError, match=r"^particle_variables: \['mass'\] not in the dataset as particle "
                                          r"variables; known: \['radius', 'spin', 'velocity'\]$"):
        to_vtk(small, tmp_path, particle_variables=["radius", "mass"])
    with pytest.raises(ExportError, match=r"^contact_variables: \['slidding'\] not in the dataset as contact "
                                          r"variables; known: \[.*'sliding'"):
        to_vtk(small, tmp_path, contact_variables=["slidding"])
    with pytest.raises(ExportError, match=r"^motions: \['rolling_4'\] are not motions of fabric.decompose"):
        to_vtk(small, tmp_path, motions=["rolling_4"])
    bare = small.drop_vars([n for n in fabric.schema.MOTIONS if n in small])
    with pytest.raises(ExportError, match=r"^classify: classifying by 'rolling_3' needs the motions "
                                          r"\['sliding', 'rolling_3'\]"):
        to_vtk(bare, tmp_path, motions=None, classify="rolling_3")
    with pytest.raises(ExportError, match=r"^ds: needs the particle variable 'position' with dims"):
        to_vtk(small.drop_vars("position"), tmp_path)
    with pytest.raises(ExportError, match=r"^stride: expected a positive integer, not 0$"):
        to_vtk(small, tmp_path, stride=0)
    with pytest.raises(ExportError, match=r"^time: slice\(1.0, 2.0, None\) selects no snapshot; the dataset's "
                                          r"times run from 0.048\d+ to 0.049\d+ s$"):
        to_vtk(small, tmp_path, time=slice(1.0, 2.0))
    assert not any(tmp_path.iterdir())  # nothing written on bad input
    to_vtk(small, tmp_path, motions=None, classify=None, contact_variables=[])
    before = (tmp_path / "contacts.pvd").read_bytes()
    with pytest.raises(FileExistsError, match=r"contacts.pvd'\] exist: an earlier export; pass overwrite=True"):
        to_vtk(small, tmp_path)
    assert (tmp_path / "contacts.pvd").read_bytes() == before
    assert set(read_vtu(tmp_path / "contacts_000000.vtu")["cell"]) == {"p", "q", "q_is_wall"}
    # the command line names its flags
    assert main(["export-vtk", str(demo_archive), str(tmp_path / "cli"), "--contact-variables", "slidding"]) == 2
    assert "fabric export-vtk: --contact-variables: ['slidding'] not in the dataset" in capsys.readouterr().err


def test_ovito_particles_are_polydata_that_vtk_reads_back(motions, tmp_path):
    """``ovito=True``: uncompressed PolyData points (OVITO 3.17 reads these, checked by hand;
    it refuses .vtu and compressed arrays), the same values as the .vtu."""
    ds = motions.isel(time=[0, 5])
    targets = to_vtk(ds, tmp_path, motions=None, classify=None, ovito=True)
    entries = read_pvd(targets["ovito_particles"])
    assert [t for t, _ in entries] == ds["time"].values.tolist()
    for t, (_, path) in enumerate(entries):
        assert path.suffix == ".vtp" and "compressor" not in path.read_text()[:300]
        reader = vtk_xml.vtkXMLPolyDataReader()
        reader.SetFileName(str(path))
        reader.Update()
        poly = reader.GetOutput()
        assert poly.GetNumberOfPoints() == poly.GetNumberOfVerts() == ds.sizes["particle"]
        np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), ds["position"].values[t])
        data = poly.GetPointData()
        np.testing.assert_array_equal(vtk_to_numpy(data.GetArray("id")), ds["particle"].values)
        for name in ("radius", "velocity", "spin"):
            np.testing.assert_array_equal(vtk_to_numpy(data.GetArray(name)), ds[name].values[t])
        same = read_vtu(tmp_path / path.with_suffix(".vtu").name)
        assert set(same["point"]) == {data.GetArrayName(k) for k in range(data.GetNumberOfArrays())}


PARAVIEW_CHECK = """
import json, sys
from paraview.simple import PVDReader, UpdatePipeline, servermanager
out = {}
for series in ("particles", "contacts"):
    reader = PVDReader(FileName=sys.argv[1] + "/" + series + ".pvd")
    times = list(reader.TimestepValues)
    counts = []
    for t in times:
        UpdatePipeline(time=t, proxy=reader)
        grid = servermanager.Fetch(reader)
        counts.append([grid.GetNumberOfPoints(), grid.GetNumberOfCells()])
    out[series] = {"times": times, "counts": counts, "arrays": sorted(reader.CellData.keys())}
print("RESULT " + json.dumps(out))
"""


@pytest.mark.skipif(shutil.which("pvbatch") is None, reason="ParaView's pvbatch (Debian: paraview) is not installed")
def test_paraview_opens_the_series(motions, demo_export, tmp_path):
    """ParaView itself (its PVD reader, pvbatch) sees the times, counts and arrays."""
    script = tmp_path / "check.py"
    script.write_text(PARAVIEW_CHECK)
    run = subprocess.run(["pvbatch", str(script), str(demo_export)], capture_output=True, text=True, timeout=900,
                         check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    line = next(x for x in run.stdout.splitlines() if x.startswith("RESULT "))
    seen = json.loads(line[len("RESULT "):])
    times = motions["time"].values.tolist()
    active = motions["active"].values.sum(axis=1).tolist()
    assert seen["particles"]["times"] == seen["contacts"]["times"] == times
    assert seen["particles"]["counts"] == [[150, 150]] * len(times)
    assert seen["contacts"]["counts"] == [[2 * n, n] for n in active]
    assert {"motion_class", "sliding", "rolling_3", "force_normal", "p", "q"} <= set(seen["contacts"]["arrays"])


def test_cli_options_choose_snapshots_and_variables(motions, demo_archive, tmp_path):
    t = motions["time"].values
    assert main(["export-vtk", str(demo_archive), str(tmp_path), "--time", repr(float(t[3])), repr(float(t[12])), "--stride", "4",
                 "--contact-variables", "sliding,motion_class", "force_normal", "--particle-variables", "none",
                 "--classify", "rolling_1"]) == 0
    entries = read_pvd(tmp_path / "contacts.pvd")
    assert [x for x, _ in entries] == t[3:13:4].tolist()
    lines = read_vtu(entries[0][1])
    assert set(lines["cell"]) == {"p", "q", "q_is_wall", "sliding", "motion_class", "force_normal"}
    on = motions["active"].values[3]
    np.testing.assert_array_equal(lines["cell"]["motion_class"],
                                  rolling_sliding.classify(motions, rolling="rolling_1").values[3, on])
    assert set(read_vtu(read_pvd(tmp_path / "particles.pvd")[0][1])["point"]) == {"id"}


def test_clump_contacts_join_the_member_spheres(tmp_path):
    """Clumps: the arms start at the bodies' centres of mass, the lines at the spheres' centres."""
    ds = read_yade(str(HERE / "data" / "yade" / "clumps" / "clumps_*.npz"))
    to_vtk(ds, tmp_path, stride=7)
    for k, (_, path) in enumerate(read_pvd(tmp_path / "contacts.pvd")):
        t = 7 * k
        lines = read_vtu(path)
        on = ds["active"].values[t]
        ends = lines["points"][lines["connectivity"].reshape(-1, 2)]
        ids = ds["particle"].values
        x_p = ds["position"].values[t][np.searchsorted(ids, ds["p"].values[on])]
        x_q = ds["position"].values[t][np.searchsorted(ids, ds["q"].values[on])]
        q_image = x_q + ds["image"].values[t, on] @ ds["cell"].values[t].T
        scale = float(np.abs(ds["position"]).max())
        np.testing.assert_allclose(ends[:, 0], x_p, rtol=0, atol=1e-15 * scale)
        np.testing.assert_allclose(ends[:, 1], q_image, rtol=0, atol=16 * np.finfo(float).eps * scale)
        length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
        np.testing.assert_allclose(length, ds["radius_p"].values[t, on] + ds["radius_q"].values[t, on]
                                   - ds["overlap"].values[t, on], rtol=1e-12)
