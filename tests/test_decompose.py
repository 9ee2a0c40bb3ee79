"""``fabric.decompose``: the labelled, dask-parallel wrapper."""

import warnings

import dask
import dask.array as da
import numpy as np
import pytest
import xarray as xr

import fabric
from fabric import kinematics as kin
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes


@pytest.fixture(params=[False, True], ids=["3d", "2d"])
def ds(request):
    return random_contacts(6, 40, planar=request.param, seed=4)


def expected_motions(ds):
    planar = ds.sizes["i"] == 2
    return [m for m in fabric.ALL_MOTIONS if not (planar and m == "twisting")]


def test_adds_every_motion_with_metadata(ds):
    out = fabric.decompose(ds)
    planar = ds.sizes["i"] == 2
    for name in expected_motions(ds):
        spec = fabric.schema.MOTIONS[name]
        assert out[name].dims == spec.dims_for(planar), name
        assert out[name].attrs["units"] == spec.units
        assert "Kuhn and Bagi (2005)" in out[name].attrs["reference"]
        assert out[name].dtype == np.float64
    assert ("twisting" in out) is not planar
    # the input is kept as it was
    xr.testing.assert_identical(out[list(ds.data_vars)], ds)


def test_values_equal_the_kernels(ds):
    out = fabric.decompose(ds, backend="numpy")
    v = {k: ds[k].values for k in ds.data_vars}
    d = kin.deformation(v["velocity_p"], v["spin_p"], v["arm_p"], v["velocity_q"], v["spin_q"], v["arm_q"])
    np.testing.assert_array_equal(out["deformation"].values, d)
    r1 = kin.rolling_1(v["spin_p"], v["spin_q"], v["normal"])
    np.testing.assert_array_equal(out["rolling_1"].values, r1)


def test_numba_engine_equals_numpy_reference(ds):
    a = fabric.decompose(ds, backend="numpy")
    b = fabric.decompose(ds, backend="numba")
    for name in expected_motions(ds):
        scale = float(np.abs(a[name]).max())
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=1e-13 * scale, err_msg=name)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_dask_is_lazy_keeps_chunks_and_equals_eager(ds, engine):
    chunked = ds.chunk({"time": 2, "contact": 16})
    with raise_if_dask_computes():
        out = fabric.decompose(chunked, backend=engine)
    eager = fabric.decompose(ds, backend=engine)
    for name in expected_motions(ds):
        assert isinstance(out[name].data, da.Array), name
        assert out[name].chunks[:2] == ((2, 2, 2), (16, 16, 8)), name
    computed = out.compute()
    for name in expected_motions(ds):
        np.testing.assert_array_equal(computed[name].values, eager[name].values, err_msg=name)


def test_dask_threads_scheduler_many_chunks():
    ds = random_contacts(8, 300, seed=1).chunk({"time": 1, "contact": 50})
    with dask.config.set(scheduler="threads", num_workers=2):
        out = fabric.decompose(ds).compute()
    ref = fabric.decompose(ds.compute(), backend="numpy")
    for name in fabric.ALL_MOTIONS:
        scale = float(np.abs(ref[name]).max())
        np.testing.assert_allclose(out[name], ref[name], rtol=0, atol=1e-13 * scale)


def test_only_requested_motions_and_their_inputs(ds):
    out = fabric.decompose(ds, motions=["rolling_1"])
    assert set(out.data_vars) - set(ds.data_vars) == {"rolling_1"}
    # rolling_1 needs only the spins and the normal: the rest may be absent
    slim = ds[["spin_p", "spin_q", "normal"]]
    out2 = fabric.decompose(slim, motions="rolling_1")
    xr.testing.assert_identical(out2["rolling_1"], out["rolling_1"])
    # a subset computed alone equals the same motion from the full decomposition
    full = fabric.decompose(ds)
    sub = fabric.decompose(ds, motions=["rolling_3", "sliding"])
    for name in ("rolling_3", "sliding"):
        xr.testing.assert_allclose(sub[name], full[name], rtol=1e-14)


def test_accessor(ds):
    xr.testing.assert_identical(ds.fabric.decompose(["sliding"]), fabric.decompose(ds, ["sliding"]))
    assert ds.fabric.planar == (ds.sizes["i"] == 2)
    assert "eq." in type(ds.fabric).decompose.__doc__


def test_float32_stays_float32_and_mixed_promotes():
    ds32 = random_contacts(2, 30, seed=2, dtype="float32")
    out = fabric.decompose(ds32)
    assert all(out[m].dtype == np.float32 for m in fabric.ALL_MOTIONS)
    ref = fabric.decompose(ds32.map(lambda a: a.astype("float64") if a.dtype.kind == "f" else a))
    for m in ("sliding", "rolling_3", "twisting"):
        scale = float(np.abs(ref[m]).max())
        np.testing.assert_allclose(out[m], ref[m], rtol=0, atol=1e-5 * scale)
    mixed = ds32.assign(velocity_p=ds32["velocity_p"].astype("float64"))
    assert fabric.decompose(mixed, ["sliding"])["sliding"].dtype == np.float64
    assert fabric.decompose(ds32, ["sliding"], dtype="float64")["sliding"].dtype == np.float64


def test_single_snapshot_without_time_dim():
    ds = random_contacts(1, 20, seed=3).isel(time=0)
    out = fabric.decompose(ds)
    assert out["rolling_3"].dims == ("contact", "i")


def test_general_curvature_path_equals_sphere_path():
    ds = random_contacts(2, 25, seed=9)
    from fabric.kinematics.matrices import sphere_curvature

    n = ds["normal"].values
    curved = ds.drop_vars(["radius_p", "radius_q"]).assign(
        curvature_p=(("time", "contact", "i", "j"), sphere_curvature(n, ds["radius_p"].values)),
        curvature_q=(("time", "contact", "i", "j"), sphere_curvature(n, ds["radius_q"].values)),
    )
    a = fabric.decompose(ds, ["rolling_3"])["rolling_3"]
    b = fabric.decompose(curved, ["rolling_3"])["rolling_3"]
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-13 * float(np.abs(a).max()))
    lazy = fabric.decompose(curved.chunk({"time": 1}), ["rolling_3"])["rolling_3"]
    assert isinstance(lazy.data, da.Array)
    np.testing.assert_array_equal(lazy.values, b.values)


def test_inactive_contacts_stay_nan_without_warnings():
    ds = random_contacts(3, 30, seed=5)
    active = np.ones((3, 30), bool)
    active[:, ::3] = False
    ds["active"] = (("time", "contact"), active)
    for name in ds.data_vars:
        if name != "active":
            ds[name] = ds[name].where(ds["active"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = fabric.decompose(ds)
        out_lazy = fabric.decompose(ds.chunk({"time": 1})).compute()
    for m in fabric.ALL_MOTIONS:
        assert out[m].where(~ds["active"]).isnull().all(), m
        assert out[m].where(ds["active"]).notnull().any(), m
        xr.testing.assert_allclose(out_lazy[m], out[m])


# --- bad input -------------------------------------------------------------------


def test_missing_variable_names_it(ds):
    with pytest.raises(fabric.ContractError, match=r"(?s)missing variable 'arm_q'.*missing variable 'spin_p'"):
        fabric.decompose(ds.drop_vars(["arm_q", "spin_p"]))


def test_wrong_dims_names_expected_and_found():
    ds = random_contacts(2, 10)
    bad = ds.assign(radius_p=ds["radius_p"].rename(contact="particle"))
    with pytest.raises(fabric.ContractError, match=r"'radius_p' has dims \('time', 'particle'\); expected \('time', 'contact'\)"):
        fabric.validate(bad)
    with pytest.raises(fabric.ContractError, match="radius_p"):
        fabric.decompose(bad)


def test_missing_curvature_for_rolling_3():
    ds = random_contacts(2, 10).drop_vars(["radius_p", "radius_q"])
    with pytest.raises(fabric.ContractError, match="rolling_3 needs the surface curvature"):
        fabric.decompose(ds)
    assert "sliding" in fabric.decompose(ds, ["sliding"])  # the rest is fine


def test_vector_dim_of_wrong_size():
    ds = random_contacts(2, 10).pad(i=(0, 1))
    with pytest.raises(fabric.ContractError, match="dim 'i' has 4 components"):
        fabric.decompose(ds)


def test_non_unit_normals_error_and_normalize(ds):
    bad = ds.assign(normal=2.0 * ds["normal"])
    with pytest.raises(fabric.ContractError, match=r"'normal': 240 of 240 vectors are not unit length.*normalize=True"):
        fabric.decompose(bad)
    fixed = fabric.decompose(bad, normalize=True)
    ref = fabric.decompose(ds)
    for m in ("sliding", "rolling_1", "rolling_3"):
        xr.testing.assert_allclose(fixed[m], ref[m], rtol=1e-13)
    xr.testing.assert_identical(fixed["normal"], bad["normal"])  # the user's data is unchanged
    fixed_np = fabric.decompose(bad, normalize=True, backend="numpy")
    xr.testing.assert_allclose(fixed_np["rolling_3"], ref["rolling_3"], rtol=1e-13)


def test_non_unit_normals_on_dask_error_at_compute(ds):
    bad = ds.assign(normal=1.01 * ds["normal"]).chunk({"time": 3})
    out = fabric.decompose(bad)  # lazy: nothing is checked that needs values
    with pytest.raises(fabric.ContractError, match="not unit length"):
        out.compute()
    with pytest.raises(fabric.ContractError, match="not unit length"):
        fabric.validate(bad, values=True)


def test_integer_dtype_is_a_clear_error():
    ds = random_contacts(2, 10)
    bad = ds.assign(velocity_p=(ds["velocity_p"] * 1e3).astype(int))
    with pytest.raises(fabric.ContractError, match=r"'velocity_p' has dtype int64; expected floating point"):
        fabric.decompose(bad)


def test_non_positive_radius_is_an_error():
    ds = random_contacts(2, 10)
    bad = ds.assign(radius_q=ds["radius_q"].where(ds["contact"] != 3, 0.0))
    with pytest.raises(fabric.ContractError, match=r"'radius_q': 2 radii are not positive"):
        fabric.decompose(bad)


def test_nan_in_active_contacts_propagates_and_is_counted():
    ds = random_contacts(2, 10)
    v = ds["velocity_p"].values.copy()
    v[0, 3, 1] = np.nan
    v[1, 7, :] = np.nan
    bad = ds.assign(velocity_p=(ds["velocity_p"].dims, v))
    with pytest.warns(fabric.FabricWarning, match=r"NaN in active contacts.*velocity_p: 2"):
        out = fabric.decompose(bad)
    assert np.isnan(out["sliding"].values[0, 3]).all()
    assert np.isnan(out["rigid_velocity"].values[1, 7]).all()
    assert np.isfinite(out["sliding"].values[0, 4]).all()


def test_twisting_in_2d_and_unknown_motion():
    ds2 = random_contacts(2, 10, planar=True)
    with pytest.raises(ValueError, match="'twisting' does not exist in a 2D scene"):
        fabric.decompose(ds2, ["twisting"])
    with pytest.raises(ValueError, match=r"unknown motions \['rolling'\]"):
        fabric.decompose(ds2, ["rolling"])
    with pytest.raises(ValueError, match="backend must be"):
        fabric.decompose(ds2, backend="fortran")


def test_wrong_component_labels():
    ds = random_contacts(2, 10).assign_coords(i=["a", "b", "c"])
    with pytest.raises(fabric.ContractError, match=r"coordinate 'i' is \('a', 'b', 'c'\)"):
        fabric.validate(ds)


# --- the contract, alike on both engines (issue 12) --------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from .strategies import pairs  # noqa: E402

#: A way to break one value of the dataset: (variable, component or None, value).
_BAD_VALUES = st.one_of(
    st.tuples(st.just("normal"), st.none(), st.floats(0.5, 2.0)),           # scaled: off unit length (or not)
    st.tuples(st.sampled_from(["normal", "velocity_p", "arm_q", "spin_p"]), st.integers(0, 2),
              st.sampled_from([np.inf, -np.inf, np.nan])),
    st.tuples(st.sampled_from(["radius_p", "radius_q"]), st.none(),
              st.sampled_from([0.0, -1e-3, -np.inf, np.inf, np.nan, 1e-300])),
    st.tuples(st.just("overlap"), st.none(), st.floats(0.0, 3.0)),           # a fraction of R_p + R_q
)


def _dataset(contacts: list[dict], overlap: float) -> xr.Dataset:
    names = ["normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q", "radius_p", "radius_q"]
    data = {n: np.stack([c[n] for c in contacts])[None] for n in names}
    data["overlap"] = overlap * (data["radius_p"] + data["radius_q"])
    shrink = 1.0 - overlap
    data["arm_p"] = data["arm_p"] * shrink
    data["arm_q"] = data["arm_q"] * shrink
    ds = xr.Dataset({n: (("time", "contact", "i")[: v.ndim], v) for n, v in data.items()},
                    coords={"i": ["x", "y", "z"], "p": ("contact", np.arange(len(contacts))),
                            "q": ("contact", np.arange(len(contacts)) + 100)})
    ds["active"] = (("time", "contact"), np.ones((1, len(contacts)), bool))
    return ds


def _break(ds: xr.Dataset, where: int, bad) -> xr.Dataset:
    name, component, value = bad
    values = ds[name].values.copy()
    if name == "normal" and component is None:
        values[0, where] *= value
    elif name == "overlap":
        values[0, where] = value * (ds["radius_p"].values[0, where] + ds["radius_q"].values[0, where])
    elif component is None:
        values[0, where] = value
    else:
        values[0, where, component] = value
    return ds.assign({name: (ds[name].dims, values)})


def _outcome(ds, engine, lazy):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = fabric.decompose(ds.chunk({"contact": 2}) if lazy else ds, backend=engine).compute()
        except fabric.ContractError as err:
            return ("error", str(err)), None
    return ("ok", sorted(str(w.message) for w in caught)), out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(pairs(3), min_size=3, max_size=3), st.floats(0.0, 0.5), st.integers(0, 2), _BAD_VALUES,
       st.sampled_from([False, False, False, True]))  # dask input costs 0.2 s a call: one draw in four
def test_both_engines_give_the_same_answer_or_the_same_error(contacts, overlap, where, bad, lazy):
    """Every bad input: the numba and numpy engines raise the same ContractError, or warn
    alike and give the same motions (NaN where NaN), on numpy or dask input."""
    ds = _break(_dataset(contacts, overlap), where, bad)
    (kind_a, said_a), a = _outcome(ds, "numba", lazy)
    (kind_b, said_b), b = _outcome(ds, "numpy", lazy)
    assert (kind_a, said_a) == (kind_b, said_b)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if kind_a == "error":
            with pytest.raises(fabric.ContractError):  # validate refuses what the kernels refuse
                fabric.validate(ds)
            return
        fabric.validate(ds)  # and accepts what they accept
    for m in fabric.ALL_MOTIONS:
        x, y = a[m].values, b[m].values
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=m)
        scale = np.nanmax(np.abs(y), initial=1e-300)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * scale, err_msg=m)


#: One value broken in a history with inactive (NaN) contacts: (variable, contact, active?,
#: how), the contact's values changed in snapshot 1 (``how`` a factor for the normal, else the value).
_SCREENED_CASES = [
    ("arm_q", 3, False, np.inf),                  # inf where inactive: an error all the same
    ("velocity_q", 5, True, np.nan),              # NaN where active: counted in a warning
    ("spin_p", 5, True, -np.inf),
    ("normal", 7, True, 1 + 1.0001 * 1e-6),       # just off unit length (float64's tolerance)
    ("normal", 7, True, 1 - 1.0001 * 1e-6),
    ("normal", 7, True, 1 + 0.9 * 1e-6),          # within it: screened, then accepted
    ("radius_q", 2, False, 0.0),                  # a radius not positive, where inactive
    ("radius_p", 9, True, np.inf),                # a flat wall: fine
    ("radius_p", 9, True, np.nan),
]


@pytest.mark.parametrize("lazy", [False, True], ids=["numpy", "dask"])
@pytest.mark.parametrize("motions", [None, ["sliding"], ["rigid_spin"]], ids=["all", "sliding", "rigid_spin"])
@pytest.mark.parametrize("case", _SCREENED_CASES, ids=lambda c: f"{c[0]}-{c[3]}")
def test_the_kernels_screen_flags_what_the_exact_pass_refuses(case, motions, lazy, monkeypatch):
    """The 3D fused kernel screens the value rules in its own pass, and the exact pass runs
    only where it flags a contact: every input gives the error or warnings of the exact pass
    run first (the numpy backend, and the numba one with the screen off), and the same bits."""
    from fabric.kinematics import fused

    name, contact, active, how = case
    ds = random_contacts(3, 12, seed=2, overlap_fraction=0.05)
    inactive = np.zeros((3, 12), bool)
    inactive[1, [3, 2]] = True  # contacts 3 and 2 of snapshot 1 do not exist: NaN everywhere
    ds = ds.copy(deep=True)
    for v in ds.data_vars:
        ds[v].values[inactive] = np.nan
    ds["active"] = (("time", "contact"), ~inactive)
    assert ds["active"].values[1, contact] == active
    values = ds[name].values
    if name == "normal":
        values[1, contact] *= how
    elif values.ndim == 3:
        values[1, contact, 1] = how
    else:
        values[1, contact] = how

    def outcome(backend):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                out = fabric.decompose(ds.chunk({"contact": 4}) if lazy else ds, motions, backend=backend).compute()
            except fabric.ContractError as err:
                return "error", str(err), None
        return "ok", sorted(str(w.message) for w in caught), out

    kind, said, screened = outcome("numba")
    assert outcome("numpy")[:2] == (kind, said)
    monkeypatch.setattr(fused, "SCREENED", ())
    assert outcome("numba")[:2] == (kind, said)
    if kind == "ok":
        exact_first = outcome("numba")[2]
        for m in fabric.ALL_MOTIONS:
            if m in screened:
                np.testing.assert_array_equal(screened[m].values.view(np.uint64),
                                              exact_first[m].values.view(np.uint64), err_msg=m)
