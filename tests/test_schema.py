"""``fabric.schema`` is the one declaration of each motion: what it reads, its core dims."""

import dask.array as da
import numpy as np
import pytest
import xarray as xr

import fabric
from fabric import schema
from fabric.decompose import decompose_arrays, variables_read
from fabric.synthetic import random_contacts


def _with_overlap(planar):
    ds = random_contacts(3, 24, planar=planar, seed=11)
    return ds.assign(overlap=0.01 * ds["radius_p"])


def _inputs_in_graph(result: xr.DataArray, ds: xr.Dataset) -> set[str]:
    """The variables of ``ds`` whose dask arrays ``result`` is computed from."""
    keys = {k[0] if isinstance(k, tuple) else k for k in dict(result.data.__dask_graph__())}
    return {name for name in ds.data_vars if ds[name].data.name in keys}


@pytest.mark.parametrize("planar", [False, True], ids=["3d", "2d"])
def test_each_motion_reads_exactly_what_the_schema_declares(planar):
    """Every motion of the schema, decomposed alone from a dataset holding every input:
    the computation reads its declared inputs (with the radii, overlap and active where
    it declares the curvature) and nothing else, and fails naming each one left out."""
    ds = _with_overlap(planar).chunk({"time": 1, "contact": 12})
    for name in schema.motion_list(None, planar):
        spec = schema.MOTIONS[name]
        declared = set(spec.inputs) | ({"radius_p", "radius_q", "overlap"} if spec.curvature else set()) | {"active"}
        assert set(variables_read(ds, [name])) == declared, name
        out = fabric.decompose(ds, [name])
        assert _inputs_in_graph(out[name], ds) == declared, name
        assert out[name].dims == spec.dims_for(planar)
        # only the declared variables: enough
        alone = fabric.decompose(ds[sorted(declared)], [name])
        xr.testing.assert_identical(alone[name].compute(), out[name].compute())
        for missing in spec.inputs:
            with pytest.raises(fabric.ContractError, match=f"missing variable '{missing}'"):
                fabric.decompose(ds.drop_vars(missing), [name])


def test_core_dims_and_motion_list():
    assert schema.core_dims("normal") == ("i",) and schema.core_dims("radius_p") == ()
    assert schema.core_dims("spin_p", planar=True) == () and schema.core_dims("curvature_p") == ("i", "j")
    assert schema.core_dims("twisting", planar=True) is None
    assert schema.motion_list(None, planar=True) == tuple(m for m in schema.MOTIONS if m != "twisting")
    assert schema.motion_list("sliding, rolling_3,sliding") == ("sliding", "rolling_3")
    with pytest.raises(ValueError, match="'twisting' does not exist in a 2D scene"):
        schema.motion_list(["twisting"], planar=True)
    with pytest.raises(ValueError, match=r"unknown motions \['rolling_4'\]"):
        schema.motion_list("rolling_4")
    assert schema.inputs_of(["rolling_1"]) == ("normal", "spin_p", "spin_q")
    assert schema.inputs_of(["rolling_3"], "curvature")[-2:] == ("curvature_p", "curvature_q")


def test_the_pipeline_reads_the_same_motion_list(tmp_path):
    """``decompose_archive`` of a 2D archive: every motion of the plane and no twisting
    (the pipeline kept twisting in its list in 2D); twisting asked for is refused as by
    ``decompose``."""
    from fabric import pipeline

    archive = fabric.io.to_archive(random_contacts(4, 30, planar=True, seed=2), tmp_path / "plane.nc")
    out = pipeline.decompose_archive(archive, tmp_path / "motions.nc", progress=False)
    got = fabric.open_archive(out)
    assert [m for m in schema.MOTIONS if m in got] == list(schema.motion_list(None, planar=True))
    assert "twisting" not in got.attrs["fabric_pipeline"]
    got.close()
    with pytest.raises(ValueError, match="'twisting' does not exist in a 2D scene"):
        pipeline.decompose_archive(archive, tmp_path / "twist.nc", motions=["twisting"], progress=False)


@pytest.mark.parametrize("lazy", [False, True], ids=["numpy", "dask"])
def test_the_array_core_equals_the_labelled_shell(lazy):
    """``decompose_arrays`` on plain arrays (loop dims first, core dims last, per the
    schema) gives the bits of ``decompose``; dask in, dask out, nothing computed early."""
    ds = _with_overlap(False)
    planar = False
    names = variables_read(ds)
    arrays = {n: ds[n].transpose("time", "contact", *schema.core_dims(n, planar)).data
              for n in names if n != "active"}
    if lazy:
        arrays = {n: da.from_array(a, chunks=(1, 8) + a.shape[2:]) for n, a in arrays.items()}
    got = decompose_arrays(arrays, schema.motion_list(None), planar=planar, geometry="spheres",
                           active=ds["active"].values)
    expected = fabric.decompose(ds)
    for name, value in got.items():
        assert isinstance(value, da.Array) is lazy
        np.testing.assert_array_equal(np.asarray(value), expected[name].values, err_msg=name)
