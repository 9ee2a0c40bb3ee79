"""Cautions from the project's own measurements (``fabric.cautions``) on real histories:
the embedded YADE sample (snapshots 508 steps apart) and the every-step dense fixture.
Both have orientations (recorder v3): ``increments=True`` takes configuration increments
there, which integrate no sampled rate and are not cautioned; the rates are asked for by
name (``increments="rates"``)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import xarray as xr

import fabric
from fabric.analyses import rolling_sliding as rs
from fabric.cautions import SUPPORTED_STRIDE, SparseIncrementsWarning
from fabric.cli import main
from fabric.data import load_sample
from fabric.io import read_yade, to_archive

DENSE = Path(__file__).parent / "data" / "yade" / "dense"


@pytest.fixture(scope="module")
def sample():
    return fabric.decompose(load_sample())


def test_increments_over_the_sample_warn_with_the_measured_figures(sample):
    # the old code computed them silently
    with pytest.warns(SparseIncrementsWarning) as caught:
        rs.fractions(sample, increments="rates")
    message = str(caught[0].message)
    assert "increments over snapshots 508 steps apart (median; largest 508)" in message
    assert f"supports them up to {SUPPORTED_STRIDE} steps" in message
    assert "4 steps: 0.55% of the classes changed, rolling fraction off by 0.26%" in message
    assert "16 steps: 21% of the classes changed, rolling fraction off by 8.8%" in message
    assert "Classify the instantaneous rates instead" in message
    assert "Configuration increments integrate no sampled rate" in message
    assert len(caught) == 1  # once per call, not per helper


def test_rates_and_dense_increments_do_not_warn():
    ds = read_yade(sorted(str(p) for p in DENSE.glob("dense_*.npz"))[:9])  # every step
    out = fabric.decompose(ds)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rs.fractions(out, increments="rates")
        rs.fractions(out.isel(time=slice(None, None, SUPPORTED_STRIDE)), increments="rates")  # 4 steps: supported
        rs.fractions(out)  # instantaneous rates: nothing to caution
        # the fixture has orientations (recorder v3): True means configuration increments,
        # which integrate no sampled rate and do not warn at any stride
        rs.fractions(out.isel(time=[0, 8]), increments=True)
    with pytest.warns(SparseIncrementsWarning, match="snapshots 8 steps apart"):
        rs.fractions(out.isel(time=[0, 8]), increments="rates")


def test_the_warning_is_filterable_by_its_class(sample):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=SparseIncrementsWarning)
        inc = rs.fractions(sample, increments="rates")
    assert inc.sizes["time"] == sample.sizes["time"] - 1


def test_lazy_input_is_not_read_for_the_check(sample):
    from tests import raise_if_dask_computes

    lazy = sample.chunk({"time": 5})
    with raise_if_dask_computes():
        rs.classify(lazy, increments="rates")  # the step coordinate is lazy too: not computed, no check


def test_fabric_summarize_increments_warns_on_the_sample(tmp_path, sample, capsys):
    archive = tmp_path / "sample.nc"
    to_archive(sample[["active", "sliding", "rolling_3", "normal"]], archive, mode="w")
    rc = main(["summarize", str(archive), "-o", str(tmp_path / "summary.nc"), "--increments"])
    assert rc == 0
    # the command line prints it (fabric.cli's warning format); on the old code it said nothing
    assert "fabric summarize: warning: increments over snapshots 508 steps apart" in capsys.readouterr().err


def test_configuration_increments_on_the_sample_do_not_warn(sample):
    """The sample has orientations: ``increments=True`` takes them at its 508-step stride,
    silently, and says so."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        inc = rs.fractions(sample, increments=True)
    assert "from the two configurations" in inc.attrs["over"]
    assert inc.sizes["time"] == sample.sizes["time"] - 1
    # at 508 steps the two kinds differ: the integrated rates are what the stride study cautions
    with pytest.warns(SparseIncrementsWarning):
        rates = rs.fractions(sample, increments="rates")
    assert float(abs(inc - rates).max()) > 0.05


def test_fabric_summarize_increments_on_the_sample_takes_configurations(tmp_path, capsys):
    """``fabric summarize --increments`` on an archive of the sample (orientations included):
    configuration increments, stated in the summary and on stderr, no warning."""
    archive = tmp_path / "sample.nc"
    to_archive(load_sample(), archive, mode="w")
    rc = main(["summarize", str(archive), "-o", str(tmp_path / "summary.nc"), "--increments"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "warning" not in err
    assert "fabric summarize: increments: configuration" in err
    with xr.open_dataset(tmp_path / "summary.nc") as summary:
        assert summary.attrs["increment_kind"].startswith("configuration")
        assert summary.sizes["time"] == 19
