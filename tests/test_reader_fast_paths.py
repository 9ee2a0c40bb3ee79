"""The reader's fast paths (issue 13, session 8) give bit for bit what they replace.

Each numpy path of ``fabric.io.frames`` and ``fabric.contacts`` is compared with the
numpy or xarray expression it stands for (values as bit patterns: NaN and -0 included,
attributes, dims), on drawn data, at the edges where the fast path falls back (values
within a hair of a half cell, ill-conditioned cells, singular cells, dask input).
"""

from __future__ import annotations

import dask.array as da
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from fabric import contacts
from fabric.io import dump_checks, frames


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


def _old_cells(cells, at, vectors, periodic):
    return np.where(periodic, np.round(np.linalg.solve(cells[at], vectors[..., None])[..., 0]), 0.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 400), shear=st.floats(0.0, 0.9),
       near=st.sampled_from([0.0, 1e-15, 1e-12, 1e-7, 1e-3]), dims=st.sampled_from([2, 3]))
def test_whole_cells_rounds_as_one_solve_a_row(seed, n, shear, near, dims):
    """One inverse a snapshot: the same whole cells as an LU solve per row, also for vectors
    a hair from a half cell (where the two may round apart) and sheared cells."""
    rng = np.random.default_rng(seed)
    snapshots = 7
    cells = np.zeros((snapshots, dims, dims))
    for k in range(dims):
        cells[:, k, k] = rng.uniform(0.5, 2.0, snapshots)
    cells[:, 0, 1] = shear * cells[:, 1, 1] * rng.uniform(-1, 1, snapshots)
    at = rng.integers(0, snapshots, n)
    k = np.round(rng.uniform(-3, 3, (n, dims))) + np.where(rng.random((n, dims)) < 0.5, 0.5, rng.uniform(-0.5, 0.5))
    k += near * rng.choice([-1.0, 1.0], (n, dims))
    vectors = np.einsum("nij,nj->ni", cells[at], k)
    periodic = rng.random(dims) < 0.7
    got = frames._whole_cells(cells, at, vectors, periodic)
    np.testing.assert_array_equal(_bits(got), _bits(_old_cells(cells, at, vectors, periodic)))


def test_whole_cells_falls_back_where_the_inverse_is_not_enough():
    """Ill-conditioned cells (solved row by row), non-finite results and singular cells
    (the solve's LinAlgError, as before)."""
    rng = np.random.default_rng(3)
    cells = np.stack([np.diag([1.0, 1.0, 1.0]), [[1.0, 0.999999, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1.0]]])
    at = rng.integers(0, 2, 500)
    vectors = rng.uniform(-2, 2, (500, 3))
    periodic = np.array([True, True, False])
    np.testing.assert_array_equal(_bits(frames._whole_cells(cells, at, vectors, periodic)),
                                  _bits(_old_cells(cells, at, vectors, periodic)))
    vectors[3, 0] = np.inf
    np.testing.assert_array_equal(_bits(frames._whole_cells(cells, at, vectors, periodic)),
                                  _bits(_old_cells(cells, at, vectors, periodic)))
    singular = cells.copy()
    singular[1] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        _old_cells(singular, at, vectors, periodic)
    with pytest.raises(np.linalg.LinAlgError):
        frames._whole_cells(singular, at, vectors, periodic)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), span=st.sampled_from([3, 200, 10**7]),
       dtype=st.sampled_from([np.int64, np.int32]))
def test_unique_pairs_is_numpys_row_unique(seed, n, span, dtype):
    """The mask of possible keys (few ids) and the sorted keys (many) give ``np.unique(axis=0)``."""
    rng = np.random.default_rng(seed)
    p = rng.integers(-5, span, n).astype(dtype)
    q = (p + rng.integers(1, 40, n)).astype(dtype)
    pairs, column = frames._unique_pairs(p, q)
    want, inverse = np.unique(np.stack([p, q], axis=1), axis=0, return_inverse=True)
    assert pairs.dtype == want.dtype
    np.testing.assert_array_equal(pairs, want)
    np.testing.assert_array_equal(column, inverse.reshape(-1))


def _variables(seed, n_time=6, n_particle=9, n_contact=13, vector=True):
    rng = np.random.default_rng(seed)
    dims = ("time", "particle", "i") if vector else ("time", "particle")
    values = rng.normal(size=(n_time, n_particle, 3) if vector else (n_time, n_particle))
    values[rng.random(values.shape) < 0.1] = np.nan
    values[rng.random(values.shape) < 0.1] = -0.0
    variable = xr.Variable(dims, values, {"units": "m", "long_name": "x"})
    index = xr.Variable(("contact",), rng.integers(0, n_particle, n_contact))
    active = xr.Variable(("time", "contact"), rng.random((n_time, n_contact)) < 0.6)
    return rng, variable, index, active


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), vector=st.booleans())
def test_at_contacts_is_isel_then_where(seed, vector):
    _, variable, index, active = _variables(seed, vector=vector)
    got = contacts._at_contacts(variable, index, active)
    want = variable.isel(particle=index).where(active)
    assert got.identical(want)
    np.testing.assert_array_equal(_bits(got.values), _bits(want.values))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), engine_attrs=st.sampled_from([{}, {"source": "engine"}]))
def test_engine_where_given_is_xarrays_where(seed, engine_attrs):
    rng, _, _, active = _variables(seed)
    shape = (*active.shape, 3)
    engine = xr.Variable(("time", "contact", "i"), rng.normal(size=shape), engine_attrs)
    engine.values[rng.random(shape) < 0.2] = np.nan
    computed = xr.Variable(("time", "contact", "i"), rng.normal(size=shape), {"units": "m"})
    computed.values[rng.random(shape) < 0.1] = np.nan
    got = contacts._engine_where_given(engine, active, computed)
    want = xr.where(engine.notnull().all("i"), engine.where(active), computed)
    assert got.identical(want)
    np.testing.assert_array_equal(_bits(got.values), _bits(want.values))


def test_the_fast_paths_stay_lazy_on_dask_input():
    """Dask-backed variables take xarray's path: nothing is computed, the result equals it."""
    _, variable, index, active = _variables(5)
    lazy = variable.chunk({"time": 2})
    got = contacts._at_contacts(lazy, index, active)
    assert isinstance(got.data, da.Array)
    np.testing.assert_array_equal(_bits(got.values), _bits(variable.isel(particle=index).where(active).values))
    engine = xr.Variable(("time", "contact", "i"), np.ones((*active.shape, 3))).chunk({"time": 2})
    computed = xr.Variable(("time", "contact", "i"), np.zeros((*active.shape, 3)))
    out = contacts._engine_where_given(engine, active, computed)
    assert isinstance(out.data, da.Array)
    assert out.identical(xr.where(engine.notnull().all("i"), engine.where(active), computed))


def _old_half_unit(values, digits):
    a = np.abs(np.asarray(values, dtype=np.float64))
    if digits >= 17:
        return a * np.finfo(np.float64).eps / 2
    exponent = np.floor(np.log10(np.where(a > 0, a, 1.0)))
    return np.where(a > 0, 0.5 * 10.0 ** (exponent - digits + 1), 0.0)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 2000), digits=st.integers(1, 17),
       specials=st.lists(st.sampled_from([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1.7e308]), max_size=4))
def test_half_unit_looks_up_the_powers_numpy_raises(seed, n, digits, specials):
    """The looked-up powers of ten are numpy's ``10.0 ** k``, bit for bit, over the whole float
    range (subnormals to 1e308, zeros, NaN; inf takes the raising path)."""
    rng = np.random.default_rng(seed)
    values = np.concatenate([rng.normal(size=n) * 10.0 ** rng.uniform(-330, 308, n), specials])
    with np.errstate(over="ignore"):
        got, want = dump_checks.half_unit(values, digits), _old_half_unit(values, digits)
    np.testing.assert_array_equal(_bits(got), _bits(want))
