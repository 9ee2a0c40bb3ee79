"""The analyses' output schema (``fabric.analyses.outputs``): no output takes a name of the data
contract, and every analysis returns what it declares (names, dims, units).

Each analysis runs once on the embedded YADE sample, decomposed (150 spheres, 12 snapshots: a
second or two in all), in 3D, plus the 2D-only angles of the anisotropy coefficients on a
planar synthetic scene.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr

import fabric
import fabric.data
import fabric.synthetic
from fabric import analyses, schema
from fabric.analyses import directions, outputs
from fabric.pipeline import summary_dataset

#: Every name of the data contract: variables, motions, particle and wall variables, dims.
CONTRACT = (set(schema.VARIABLES) | set(schema.WALLS) | set(schema.PARTICLES)
            | {"time", "contact", "particle", "i", "j", "p", "q", "step", "cell", "cell_rate", "image",
               "q_is_wall", "active"})


def test_no_output_is_a_contract_name():
    clashes = {name: analysis for analysis, declared in outputs.ANALYSES.items() for o in declared
               for name in o.names(tuple(schema.MOTIONS)) if name in CONTRACT}
    assert not clashes, f"analysis outputs named as the contract's variables, motions or dims: {clashes}"


def test_a_name_means_one_thing():
    """An output declared by two analyses (the summary's fraction, say) has one declaration."""
    seen = {}
    for declared in outputs.ANALYSES.values():
        for o in declared:
            assert seen.setdefault(o.name, (o.dims, o.units)) == (o.dims, o.units), o.name
    assert set(seen) == set(outputs.OUTPUTS)


@pytest.fixture(scope="module")
def sample():
    ds = fabric.data.load_sample()
    return xr.merge([ds, fabric.decompose(ds)], compat="override")


def _calls(ds):
    """What each declared analysis returns on ``ds`` (its default call)."""
    tensor = analyses.fabric_tensor(ds)
    rolling = analyses.rolling_direction(ds)
    return {
        "classify": lambda: analyses.classify(ds),
        "fractions": lambda: analyses.fractions(ds),
        "ratio_distribution": lambda: analyses.ratio_distribution(ds),
        "motion_magnitudes": lambda: analyses.motion_magnitudes(ds),
        "characteristic_rate": lambda: analyses.characteristic_rate(ds),
        "orientation_groups": lambda: analyses.orientation_groups(ds),
        "particle_pair_groups": lambda: analyses.particle_pair_groups(
            ds, xr.DataArray(np.where(ds["particle"].values % 2, "odd", "even"), dims="particle",
                             coords={"particle": ds["particle"].values})),
        "fabric_tensor": lambda: xr.merge([analyses.fabric_tensor(ds, kind) for kind in analyses.tensors.KINDS]),
        "anisotropy_coefficients": lambda: analyses.anisotropy_coefficients(ds),
        "coordination_number": lambda: analyses.coordination_number(ds),
        "mechanical_coordination_number": lambda: analyses.mechanical_coordination_number(ds),
        "velocity_gradient": lambda: analyses.velocity_gradient(ds),
        "effective_radius": lambda: analyses.effective_radius(ds),
        "eigh": lambda: analyses.eigh(tensor),
        "rolling_direction": lambda: rolling,
        "angle_to": lambda: analyses.angle_to(ds),
        "circular_histogram": lambda: directions.circular_histogram(rolling),
        "circular_mean": lambda: directions.circular_mean(rolling),
        "von_mises_fit": lambda: directions.von_mises_fit(rolling),
        "orientation_tensor": lambda: directions.orientation_tensor(rolling),
        "spherical_histogram": lambda: directions.spherical_histogram(rolling),
        "summary_dataset": lambda: summary_dataset(ds, histograms=True),
        "shear_band": lambda: analyses.shear_band(_band_profile()),
        "configuration_increments": lambda: analyses.configuration_increments(_with_orientations(ds)),
    }


def _with_orientations(ds: xr.Dataset) -> xr.Dataset:
    """The sample (recorded without ``ori``) with every particle turned by one fixed rotation."""
    still = np.broadcast_to([0.5, 0.5, 0.5, 0.5], (ds.sizes["time"], ds.sizes["particle"], 4))
    return ds.assign(orientation=(("time", "particle", "quaternion"), still)).assign_coords(quaternion=list("wxyz"))


def _band_profile() -> xr.DataArray:
    """The docstring's band: an error-function velocity profile across a 40 mm gap."""
    from scipy.special import ndtr

    y = np.linspace(0.0, 0.04, 41)
    v = 0.03 * ndtr((y - 0.02) / 0.003)
    return xr.DataArray(v[None], dims=("time", "y"), coords={"y": ("y", y, {"units": "m"})}, attrs={"units": "m s-1"})


def _variables(result) -> dict[str, xr.DataArray]:
    if isinstance(result, xr.DataArray):
        return {result.name: result}
    return dict(result.data_vars)


def test_every_analysis_returns_what_it_declares(sample):
    calls = _calls(sample)
    assert set(calls) == set(outputs.ANALYSES), "an analysis declared but not run here, or run but not declared"
    motions = tuple(schema.MOTIONS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sample's sparse snapshots, NaN rolling_2 components
        for analysis, call in calls.items():
            got = _variables(call())
            declared = {name: o for o in outputs.ANALYSES[analysis] for name in o.names(motions)}
            unknown = set(got) - set(declared)
            assert not unknown, f"{analysis} returns undeclared {sorted(map(str, unknown))}"
            for name, da in got.items():
                o = declared[name]
                assert da.dims == o.dims, (analysis, name, da.dims, o.dims)
                if o.units is not None:
                    assert da.attrs.get("units") == o.units, (analysis, name, da.attrs.get("units"))
                assert da.attrs.get("long_name"), (analysis, name)
            required = {o.name for o in outputs.ANALYSES[analysis] if "{" not in o.name and not o.name.startswith("theta")}
            if analysis not in ("summary_dataset", "fabric_tensor"):
                assert required <= set(got), f"{analysis} declares {sorted(required - set(got))} but did not return them"


def test_the_2d_angles_of_the_anisotropy_coefficients():
    planar = fabric.synthetic.random_contacts(n_time=2, n_contact=40, planar=True, seed=3)
    got = analyses.anisotropy_coefficients(planar)
    for name in ("theta_a", "theta_l"):
        o = outputs.output(name)
        assert got[name].dims == o.dims and got[name].attrs["units"] == o.units == "rad"
        assert np.all(np.abs(got[name].values) <= np.pi / 2)


def test_unknown_output_names_the_declared_ones():
    with pytest.raises(KeyError, match="not a declared analysis output; declared: .*'fraction'"):
        outputs.output("contact")
