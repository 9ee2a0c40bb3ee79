"""Shear-band detection (issue 16, item 4) on constructed profiles, and on the split-bottom
LAMMPS fixture (item 7): a band the engine made, found from the engine's own velocities."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

import fabric
from fabric.analyses import fields, shear_band
from fabric.analyses.bands import FIT_FIELDS, VERDICTS, fit_band
from fabric.analyses.field_width import width_scan
from fabric.analyses.outputs import output

from . import raise_if_dask_computes

# The split-bottom fixture's 14 snapshots: 7 here, the other 7 and the log in the embedded
# sample (fabric/data/lammps-band; fixtures/lammps/make_band.sh splits them)
BAND = (Path(__file__).parent / "data" / "lammps" / "band", fabric.data.sample_path("lammps-band"))
Y = np.linspace(0.0, 0.04, 41)  # m: positions across a 40 mm gap


def _profile(values, y=Y, times=None):
    values = np.atleast_2d(values)
    times = np.arange(values.shape[0]) * 0.01 if times is None else times
    return xr.DataArray(values, dims=("time", "y"), coords={"time": times, "y": ("y", y, {"units": "m"})},
                        attrs={"units": "m s-1"})


def _erf(y, baseline, amplitude, centre, width):
    return baseline + amplitude * ndtr((y - centre) / width)


def _gauss(y, baseline, amplitude, centre, width):
    return baseline + amplitude * np.exp(-0.5 * ((y - centre) / width) ** 2)


# ------------------------------------------------------------------ constructed profiles

@settings(max_examples=40, deadline=None)
@given(centre=st.floats(0.3, 0.7), width=st.floats(0.02, 0.1), amplitude=st.floats(-2.0, 2.0).filter(
    lambda a: abs(a) > 0.05), baseline=st.floats(-1.0, 1.0), kind=st.sampled_from(["velocity", "rate"]))
def test_a_noiseless_band_is_found_where_it_was_put(centre, width, amplitude, baseline, kind):
    """The fit recovers the centre and width of an exact profile. Tolerance: curve_fit stops
    when a step changes the parameters by less than xtol = 1.5e-8 of their size (scaled to
    the span and the profile's range); 1e-6 of the span leaves a margin of 60."""
    span = Y[-1] - Y[0]
    amplitude = abs(amplitude) if kind == "rate" else amplitude
    model = _erf if kind == "velocity" else _gauss
    values = model(Y, baseline, amplitude, centre * span, width * span)
    band = shear_band(_profile(values), kind=kind)
    assert int(band.verdict[0]) == VERDICTS.index("one_band")
    assert abs(float(band.centre[0]) - centre * span) < 1e-6 * span
    assert abs(float(band.width[0]) - width * span) < 1e-6 * span
    assert abs(float(band.amplitude[0]) - amplitude) < 1e-6 * max(abs(amplitude), 1.0)
    assert band.centre.attrs["units"] == "m" and band.amplitude.attrs["units"] == "m s-1"
    assert all(band[n].attrs["long_name"] == output(n).long_name for n in FIT_FIELDS)  # one declaration


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), shift=st.floats(-1.0, 1.0), gain=st.floats(0.01, 100.0))
def test_mirrored_shifted_and_scaled_profiles_give_the_same_band(seed, shift, gain):
    """Metamorphic: a noisy profile read from the other side (y -> -y, v -> -v), moved by
    ``shift`` metres and scaled by ``gain`` has its centre mirrored and moved, its width and
    errors unchanged, its amplitude scaled. Tolerance: 1e-6 of the span, the fit's xtol
    (1.5e-8 of the parameters in the scaled problem) with a margin, and the same for the
    relative amplitude."""
    rng = np.random.default_rng(seed)
    values = _erf(Y, 0.0, 0.03, 0.021, 0.0025) + rng.normal(0.0, 0.0012, Y.size)
    span = Y[-1] - Y[0]
    base = fit_band(Y, values)
    other = fit_band(shift - Y[::-1], -gain * values[::-1])
    f = {name: k for k, name in enumerate(FIT_FIELDS)}
    assert abs(other[f["centre"]] - (shift - base[f["centre"]])) < 1e-6 * span
    for name in ("width", "centre_error", "width_error"):
        assert abs(other[f[name]] - base[f[name]]) < 1e-6 * span, name
    assert other[f["amplitude"]] == pytest.approx(gain * base[f["amplitude"]], rel=1e-6)


@pytest.mark.parametrize("kind, known_sigma", [("velocity", False), ("velocity", True), ("rate", False)])
def test_the_standard_errors_cover_the_truth_at_their_rate(kind, known_sigma):
    """Over 300 noisy profiles (independent Gaussian noise, 4 % of the velocity jump or 5 %
    of the peak), the true centre and width lie within 1.96 standard errors of the fit at the
    rate a t distribution gives: 95 % with the noise's sigma given, 94.2 % (37 residual
    degrees of freedom) with sigma estimated. Tolerance: 3.5 binomial standard deviations of
    the fraction (0.044 at n = 300; the seed is fixed, so the test is deterministic)."""
    rng = np.random.default_rng(16)
    n, centre, width = 300, 0.021, 0.0025
    if kind == "velocity":
        noise, values = 0.0012, _erf(Y, 0.0, 0.03, centre, width)
    else:
        noise, values = 0.5, _gauss(Y, 1.0, 10.0, centre, width)
    values = values + rng.normal(0.0, noise, (n, Y.size))
    sigma = np.full(Y.size, noise) if known_sigma else None
    fitted = fit_band(Y, values, sigma, kind=kind)
    expected = 0.95 if known_sigma else 0.942
    bound = 3.5 * np.sqrt(expected * (1 - expected) / n)
    for name, truth in (("centre", centre), ("width", width)):
        value, error = fitted[:, FIT_FIELDS.index(name)], fitted[:, FIT_FIELDS.index(name + "_error")]
        covered = np.mean(np.abs(value - truth) <= 1.96 * error)
        assert abs(covered - expected) <= bound, (name, covered)


def test_a_wrong_sigma_shows_in_the_errors():
    """With ``sigma`` given the errors scale with it (absolute sigma), unlike curve_fit's
    default that would rescale them by the residuals."""
    rng = np.random.default_rng(3)
    values = _erf(Y, 0.0, 0.03, 0.02, 0.003) + rng.normal(0.0, 0.001, Y.size)
    small = fit_band(Y, values, np.full(Y.size, 0.001))
    large = fit_band(Y, values, np.full(Y.size, 0.002))
    k = FIT_FIELDS.index("centre_error")
    assert large[k] == pytest.approx(2 * small[k], rel=1e-6)


@pytest.mark.parametrize("case, values, kind, why", [
    ("flat", np.zeros_like(Y), "velocity", "no band"),
    ("linear", 0.03 * Y / Y[-1], "velocity", "no band"),
    ("two steps", _erf(Y, 0, 0.015, 0.01, 0.001) + _erf(Y, 0, 0.015, 0.03, 0.001), "velocity", "two bands"),
    ("a plug", _erf(Y, 0, 0.03, 0.01, 0.001) - _erf(Y, 0, 0.03, 0.03, 0.001), "velocity", "two bands"),
    ("two peaks", _gauss(Y, 0, 1.0, 0.01, 0.002) + _gauss(Y, 0, 0.8, 0.03, 0.002), "rate", "two bands"),
    ("a dip", _gauss(Y, 1.0, -0.5, 0.02, 0.003), "rate", "no band"),
    ("beyond the edge", _erf(Y, 0, 0.03, 0.046, 0.004), "velocity", "no band"),
    ("wider than the gap", _erf(Y, 0, 0.03, 0.02, 0.02), "velocity", "no band"),
])
def test_a_profile_without_one_band_is_a_clear_error(case, values, kind, why):
    rng = np.random.default_rng(7)
    noisy = values + rng.normal(0.0, 0.01 * max(np.ptp(values), 0.03), Y.size)
    profile = _profile(np.stack([noisy, noisy]), times=np.array([0.5, 0.75]))
    with pytest.raises(fabric.BandError, match=rf"profile time=0.5: {why}"):
        shear_band(profile, kind=kind)
    band = shear_band(profile, kind=kind, errors="nan")
    assert np.isnan(band.centre).all() and np.isnan(band.width).all()
    expected = VERDICTS.index("two_bands" if why == "two bands" else "no_band")
    assert (band.verdict == expected).all()
    assert band.verdict.attrs["flag_meanings"] == " ".join(VERDICTS)


def test_a_band_narrower_than_the_sampling_is_unresolved():
    """A step between two points 1 mm apart (w = 0.1 mm): the centre is given, with an error
    of at least 1 mm / sqrt(12), and the width is NaN; verdict "unresolved", no error."""
    rng = np.random.default_rng(11)
    values = _erf(Y, 0.0, 0.03, 0.0205, 0.0001) + rng.normal(0.0, 0.0003, Y.size)
    band = shear_band(_profile(values))
    assert int(band.verdict[0]) == VERDICTS.index("unresolved")
    assert np.isnan(band.width[0]) and np.isnan(band.width_error[0])
    assert float(band.centre_error[0]) >= 0.001 / np.sqrt(12)
    assert abs(float(band.centre[0]) - 0.0205) <= 0.0005


def test_too_few_points_and_bad_arguments():
    values = _erf(Y, 0, 0.03, 0.02, 0.003)
    sparse = np.where(np.arange(Y.size) % 6 == 0, values, np.nan)  # 7 finite points
    band = shear_band(_profile(sparse), errors="nan")
    assert int(band.verdict[0]) == VERDICTS.index("too_few_points")
    with pytest.raises(fabric.BandError, match="7 finite points, at least 8 needed"):
        shear_band(_profile(sparse))
    with pytest.raises(fabric.ContractError, match="dim 'x' is not a dim of the profile"):
        shear_band(_profile(values), dim="x")
    with pytest.raises(ValueError, match="kind='speed'"):
        shear_band(_profile(values), kind="speed")
    with pytest.raises(ValueError, match="must increase strictly"):
        fit_band(Y[::-1], values)


def test_lazy_on_dask_and_equal_to_eager():
    rng = np.random.default_rng(5)
    values = _erf(Y, 0.0, 0.03, 0.02, 0.003) + rng.normal(0.0, 0.001, (6, Y.size))
    profile = _profile(values)
    with raise_if_dask_computes():
        lazy = shear_band(profile.chunk({"time": 2}))
    assert lazy.centre.chunks is not None
    eager = shear_band(profile)
    xr.testing.assert_identical(lazy.compute(), eager)


# ------------------------------------------------------------------ the split-bottom fixture

FLOOR = 100  # particle ids 1-100: the frozen floor (1-50 still, 51-100 sliding), fixtures/lammps/in.band
LX, V = 0.040, 0.03  # m, m s-1 (in.band)


@pytest.fixture(scope="module")
def split_bottom():
    def files(kind):
        return sorted(f for folder in BAND for f in folder.glob(f"{kind}_*.dump.gz"))

    return fabric.io.read_lammps(atoms=files("atoms"), contacts=files("pairs"), log=BAND[1] / "log.lammps.gz")


def _velocity_profile(ds, bins=20):
    """Mean v_y of the grains in bins of x, and its standard error, per snapshot (numpy
    binning of the engine's particle velocities)."""
    grains = ds.particle.values > FLOOR
    x = ds.position.sel(i="x").values[:, grains]
    vy = ds.velocity.sel(i="y").values[:, grains]
    edges = np.linspace(0.0, LX, bins + 1)
    which = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
    mean = np.full((ds.sizes["time"], bins), np.nan)
    error = np.full_like(mean, np.nan)
    for t in range(ds.sizes["time"]):
        count = np.bincount(which[t], minlength=bins)
        total = np.bincount(which[t], vy[t], minlength=bins)
        square = np.bincount(which[t], vy[t] ** 2, minlength=bins)
        mean[t] = total / count
        variance = (square - count * mean[t] ** 2) / (count - 1)
        error[t] = np.sqrt(np.clip(variance, 0, None) / count)
    centres = 0.5 * (edges[1:] + edges[:-1])
    coords = {"time": ds.time.values, "x": ("x", centres, {"units": "m"})}
    return (xr.DataArray(mean, dims=("time", "x"), coords=coords, attrs={"units": "m s-1"}),
            xr.DataArray(error, dims=("time", "x"), coords=coords))


def test_the_fixture_reads_and_validates(split_bottom):
    ds = split_bottom
    fabric.validate(ds)
    assert ds.sizes["time"] == 14 and ds.sizes["particle"] == 804 and ds.sizes["i"] == 3
    assert ds["periodic"].values.tolist() == [False, True, False]  # walls in x and z
    floor_vy = ds.velocity.sel(i="y").values[:, 50:100]
    assert np.all(floor_vy[1:] == V) and np.all(floor_vy[0] == 0)  # the sliding half, as dumped


def test_the_engines_velocity_profile_has_a_band_at_the_split(split_bottom):
    """The band from the grains' own v_y, binned in 1 mm slices of x (numpy): at rest (step
    0) no band; from step 1000 on (the floor slid 0.15 mm) one band in every snapshot, far
    from the linear profile of homogeneous shear (somewhere by more than 0.2 V plus three of
    that bin's standard errors). The fit agrees with the engine's profile: from
    step 2221 on, the profile interpolated at centre -+ 2 widths is within 0.1 V of the
    plateaus (an exact error function gives 0.023 and 0.977 of the jump). By symmetry (the
    mirror x -> Lx - x in the frame sliding with the floor swaps its halves) the mean centre
    of the snapshots after 0.05 s is the split, Lx/2, within 3 standard errors of that mean."""
    profile, error = _velocity_profile(split_bottom, bins=40)
    band = shear_band(profile, dim="x", sigma=error, min_amplitude=0.1 * V, errors="nan")
    assert int(band.verdict[0]) == VERDICTS.index("no_band")
    assert (band.verdict[1:] == VERDICTS.index("one_band")).all()
    departure = (np.abs(profile / V - profile.x / LX) - 3 * error / V).max("x")
    assert float(departure[1:].min()) > 0.2
    x = profile.x.values
    for t in range(3, band.sizes["time"]):
        centre, width = float(band.centre[t]), float(band.width[t])
        low, high = np.interp([centre - 2 * width, centre + 2 * width], x, profile.values[t] / V)
        assert low < 0.1 and high > 0.9, (t, low, high)
    steady = band.centre.where(band.time > 0.05, drop=True).values
    assert steady.size == 7
    assert abs(steady.mean() - LX / 2) < 3 * steady.std(ddof=1) / np.sqrt(steady.size)
    assert float(band.amplitude[3:].mean()) == pytest.approx(V, abs=3 * float(band.amplitude_error[3:].max()))


SPLIT = LX / 2  # m: the floor's split, where the band sits (fixtures/lammps/in.band)
PLATEAU_TOLERANCE = 0.1  # largest |d f / d ln w| / rms f inside the plateau of w (width_scan)


@pytest.fixture(scope="module")
def split_bottom_motions(split_bottom):
    """Sliding and Type 3 rolling of every contact (no ``contact_point``: LAMMPS dumps none, the
    fields place the contacts at p's centre plus ``arm_p``)."""
    return fabric.decompose(split_bottom, motions=["sliding", "rolling_3"])


def _rate_profile(out, motion, width, bins=40):
    """The coarse-grained local mean |motion| across x (Lucy kernel of width ``width`` [m],
    mirrored at the walls), with x in metres (``moving=True``: the box does not move here)."""
    field = fields.motion_fields(out, [motion], along="x", bins=bins, width=width, moving=True)[f"mean_abs_{motion}"]
    return field.assign_coords(x=("x", field.x_position.values[0], {"units": "m"}))


@pytest.mark.parametrize("motion", ["sliding", "rolling_3"])
def test_sliding_and_rolling_concentrate_in_the_band(split_bottom_motions, motion):
    """The contacts' coarse-grained mean sliding and Type 3 rolling rates across x (40 voxels
    of 1 mm, w = 2 mm) peak in the band. At rest (step 0) no band. While the floor has slid
    less than 0.25 mm (steps 1000, 1491) the rate is spread over the gap (4 widths exceed it:
    no band yet); from step 2221 on one band (a Gaussian peak) in every snapshot. Its centre
    wanders: the fit's standard errors (0.1-0.6 mm, from the residuals) are smaller than the
    scatter of the centres between snapshots, so the split is tested against that scatter:
    the mean centre of the snapshots is the split within 3 standard errors of the mean (the
    mirror symmetry of test_the_engines_velocity_profile_has_a_band_at_the_split), and each
    centre is within its band's width of the split (the band covers it). The peak is at
    least 0.01 V (the grains at rest at step 0 are 1e-5 m/s)."""
    band = shear_band(_rate_profile(split_bottom_motions, motion, 2e-3), dim="x", kind="rate",
                      min_amplitude=0.01 * V, errors="nan")
    verdict = band.verdict.values
    assert verdict[0] == VERDICTS.index("no_band") and (verdict[1:3] == VERDICTS.index("no_band")).all()
    assert (verdict[3:] == VERDICTS.index("one_band")).all()
    formed = band.isel(time=slice(3, None))
    centres = formed.centre.values
    assert abs(centres.mean() - SPLIT) < 3 * centres.std(ddof=1) / np.sqrt(centres.size)
    assert (np.abs(centres - SPLIT) < formed.width.values).all()
    assert (formed.amplitude.values >= 0.01 * V).all()


@pytest.mark.parametrize("motion", ["sliding", "rolling_3"])
def test_the_band_is_the_same_across_the_plateau_of_w(split_bottom_motions, motion):
    """The Weinhart et al. plateau (``width_scan``, w = 0.5-8 mm in steps of sqrt 2, on the
    snapshots with a band, tolerance 0.1) holds at least two widths at least a voxel wide;
    at each the band is found in every snapshot. Between two widths of the plateau the
    centre moves less than 3 standard errors of the difference, sqrt(e1^2 + e2^2): the kernel
    is symmetric, so widening it moves no centre of a symmetric band, and the two fits see the
    same contacts (their noise is shared, so the difference is smaller than for independent
    fits: the bound is conservative). A wider kernel only broadens the band: the width does
    not shrink by more than 3 standard errors, and grows at most as the quadrature sum of
    the kernel's standard deviations allows, plus 3 standard errors. (This is the band-across-
    widths test; test_fields had a second, with fixed widths 1, 2, 4 mm and fixed bounds.)"""
    from fabric.analyses import coarse_graining

    formed = split_bottom_motions.isel(time=slice(3, None))
    scan = width_scan(formed, lambda d, **g: fields.motion_fields(d, [motion], **g)[f"mean_abs_{motion}"],
                      np.geomspace(0.5e-3, 8e-3, 9), along="x", bins=40, tolerance=PLATEAU_TOLERANCE)
    widths = scan.width.values[scan.plateau.values]
    assert widths.size >= 2 and widths[0] >= scan.attrs["voxel"]
    bands = [shear_band(_rate_profile(formed, motion, w), dim="x", kind="rate", min_amplitude=0.01 * V)
             for w in widths]
    std = coarse_graining.STD["lucy"]
    for (wa, a), (wb, b) in itertools.combinations(zip(widths, bands), 2):
        moved = np.abs(a.centre - b.centre)
        assert (moved < 3 * np.hypot(a.centre_error, b.centre_error)).all(), (wa, wb, moved.values)
        # a Gaussian band of sigma s seen through kernels of std k_a, k_b
        grown = np.sqrt(a.width ** 2 + (std * wb) ** 2 - (std * wa) ** 2) - a.width
        error = 3 * np.hypot(a.width_error, b.width_error)
        assert (-error < b.width - a.width).all() and (b.width - a.width < grown + error).all()
