"""Out-of-core pipelines (fabric.pipeline): same results as in memory, lazy, bounded memory,
on the threaded scheduler and on a dask.distributed cluster, and crash safety when a
worker (or the client) is killed mid-run. Real netCDF files, real schedulers."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr

import fabric
from fabric import pipeline
from fabric.analyses import rolling_sliding, tensors
from fabric.data import load_sample
from fabric.decompose import variables_read
from fabric.io import open_archive, to_archive
from fabric.synthetic import random_contacts

from . import allowed_failures

distributed = pytest.importorskip("distributed")

FABRIC = [sys.executable, "-m", "fabric.cli"]


def _forbid_compute(*args, **kwargs):
    raise AssertionError("something was computed")


def _history(n_time: int, n_contact: int, block: int = 16, seed: int = 0):
    """A synthetic history (random touching spheres) in 16-snapshot blocks, ~10 % inactive."""
    for start in range(0, n_time, block):
        n = min(block, n_time - start)
        ds = random_contacts(n, n_contact, seed=seed + start, overlap_fraction=0.01)
        ds = ds.assign_coords(time=("time", 1e-3 * np.arange(start, start + n), {"units": "s"}))
        rng = np.random.default_rng(seed + start)
        active = rng.random((n, n_contact)) > 0.1
        for name, var in ds.data_vars.items():
            if var.dims[:2] == ("time", "contact") and var.dtype.kind == "f":
                mask = active if var.ndim == 2 else active[..., None]
                ds[name] = var.where(mask)
        ds["active"] = (("time", "contact"), active)
        yield ds


@pytest.fixture(scope="module")
def sample():
    return load_sample()


@pytest.fixture(scope="module")
def sample_archive(tmp_path_factory, sample):
    return to_archive(sample, tmp_path_factory.mktemp("sample") / "history.nc")


@pytest.fixture(scope="module")
def big_archive(tmp_path_factory):
    """64 snapshots x 4096 contacts (~50 MB raw): many tasks, a run of a few seconds."""
    return to_archive(_history(64, 4096), tmp_path_factory.mktemp("big") / "big.nc")


@pytest.fixture(scope="module")
def big_reference(big_archive, tmp_path_factory):
    """All motions of ``big_archive``, decomposed on the threaded scheduler."""
    return pipeline.decompose_archive(big_archive, tmp_path_factory.mktemp("ref") / "reference.nc",
                                      memory_budget="16MiB", progress=False)


def _equal(a: xr.Dataset, b: xr.Dataset, names=None) -> None:
    for name in names or a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


# ------------------------------------------------------------------------ chunk choice
def test_choose_chunks_multiples_of_the_file_and_within_budget(big_archive):
    lazy = open_archive(big_archive)
    cells = {n: v.dtype.itemsize * int(np.prod(v.shape[2:])) for n, v in lazy.data_vars.items()
             if v.dims[:2] == ("time", "contact")}
    file_t, file_c = 16, 256
    with dask.config.set(scheduler=_forbid_compute):  # metadata only: nothing is read
        for budget in ("4MiB", "16MiB", "64MiB", 1 << 30):
            for source in (big_archive, lazy):
                ch = pipeline.choose_chunks(source, budget)
                assert ch["time"] % file_t == 0 and ch["contact"] % file_c == 0, ch
                assert ch["contact"] <= 4096 // 2  # never one chunk over all contacts
                used = pipeline.OVERHEAD * ch["time"] * ch["contact"] * sum(cells.values())
                assert used <= dask.utils.parse_bytes(budget) if isinstance(budget, str) else budget
        n_t, n_c = lazy.sizes["time"], lazy.sizes["contact"]
        big = pipeline.choose_chunks(big_archive, "1GiB")  # a budget the whole history fits
        assert big["contact"] <= n_c / 2 < big["contact"] + file_c  # the most contacts short of half the dim
        assert big["time"] >= n_t and big["time"] - file_t < n_t  # time grown to the whole history, no further
        only = pipeline.choose_chunks(big_archive, "4MiB", variables=["normal", "active"])
        assert only["contact"] * only["time"] > pipeline.choose_chunks(big_archive, "4MiB")["contact"] * 16
        assert pipeline.choose_chunks(big_archive, "4MiB", time=8, contact=100) == {"time": 8, "contact": 100}
    with pytest.raises(ValueError, match="below one file chunk"):
        pipeline.choose_chunks(big_archive, "1MiB")


def test_task_memory_within_budget(big_archive):
    """The decomposition task of one chosen chunk, measured: its allocations stay within the
    budget (so OVERHEAD is not optimistic)."""
    import tracemalloc

    budget = 16 << 20
    motions = list(fabric.ALL_MOTIONS)
    ch = pipeline.choose_chunks(big_archive, budget, variables=variables_read(open_archive(big_archive), motions),
                                extra_bytes_per_cell=sum(pipeline._MOTION_BYTES.values()), time=16)
    ds = open_archive(big_archive, chunks=ch)
    dec = fabric.decompose(ds, motions)[motions].isel(time=slice(0, ch["time"]), contact=slice(0, ch["contact"]))
    dec.load(scheduler="synchronous")  # compile outside the measurement
    tracemalloc.start()
    dec = fabric.decompose(ds, motions)[motions].isel(time=slice(0, ch["time"]), contact=slice(0, ch["contact"]))
    dec.load(scheduler="synchronous")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak <= budget, (peak, budget, ch)


# ------------------------------------------------------------------------ results
def test_summarize_equals_the_eager_computation(sample, sample_archive, tmp_path):
    out = pipeline.summarize(sample_archive, tmp_path / "summary.nc", motions=list(fabric.ALL_MOTIONS),
                             histograms=True, chunks={"time": 16, "contact": 256}, progress=False)
    got = open_archive(out).load()
    dec = fabric.decompose(sample)  # in memory
    frac = rolling_sliding.fractions(dec, rolling="rolling_3")
    np.testing.assert_array_equal(got["fraction"].values, frac.values)
    np.testing.assert_array_equal(got["n_classified"].values, frac["count"].values)
    F = tensors.fabric_tensor(dec, "normal")
    np.testing.assert_allclose(got["fabric_normal"].values, F.values, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(got["n_contacts"].values, F["n_contacts"].values)
    dist = rolling_sliding.ratio_distribution(dec, "rolling_3")
    np.testing.assert_allclose(got["ratio_fraction"].values, dist.values, rtol=1e-13)
    active = dec["active"]
    for m in fabric.ALL_MOTIONS:
        v = dec[m]
        mag = np.sqrt((v**2).sum("i", skipna=m == "rolling_2")) if "i" in v.dims else abs(v)
        mean = mag.where(active).sum("contact") / active.sum("contact")
        np.testing.assert_allclose(got[f"mean_{m}"].values, mean.values, rtol=1e-13, err_msg=m)
    np.testing.assert_array_equal(got["time"].values, sample["time"].values)
    np.testing.assert_array_equal(got["step"].values, sample["step"].values)
    assert got.attrs["rolling"] == "rolling_3" and got["fraction"].attrs["units"] == "1"


def test_decompose_archive_equals_eager_and_summarize_reads_it(sample, sample_archive, tmp_path):
    motions = ["sliding", "rolling_3", "twisting"]
    out = pipeline.decompose_archive(sample_archive, tmp_path / "motions.nc", motions, memory_budget="4MiB",
                                     progress=False)
    got = open_archive(out)
    eager = fabric.decompose(sample, motions)
    _equal(got.load(), eager, motions + ["active", "normal", "radius_p", "radius_q", "force_normal"])
    assert set(got.data_vars) == set(motions) | {"active", "normal", "radius_p", "radius_q", "force_normal"}
    assert got["sliding"].encoding["chunksizes"] == (16, 256, 3)  # the input's chunking
    # summarize on the decomposed archive uses its motions as they are: the same summary
    a = open_archive(pipeline.summarize(out, tmp_path / "a.nc", progress=False)).load()
    b = open_archive(pipeline.summarize(sample_archive, tmp_path / "b.nc", progress=False)).load()
    _equal(a, b)


def _composed(dec, **kwargs):
    """summary_dataset through the composed analyses (the reference for the one-pass path)."""
    from fabric.analyses import summary as _summary

    shown = fabric.schema.motion_list(kwargs.pop("motions", None) or ("sliding", kwargs.get("rolling", "rolling_3")))
    rolling = kwargs.pop("rolling", "rolling_3")
    fabric_, histograms, bins = kwargs.pop("fabric", True), kwargs.pop("histograms", False), kwargs.pop("bins", None)
    assert _summary.covers(dec, rolling, shown, kwargs)  # the one-pass path is the one compared
    return pipeline._composed_summary(dec, rolling, shown, fabric_, histograms, bins, kwargs)


@pytest.fixture(scope="module")
def hard_motions():
    """Decomposed contacts with what the summary's edge cases need: a snapshot with no
    active contact, contacts at rest (|sliding| = 0: ratio inf, or 0/0), NaN rolling_2
    components (left out of its norm), an even and an odd number of active contacts."""
    ds = xr.concat(list(_history(12, 300, block=6, seed=3)), "time")
    dec = fabric.decompose(ds, ["sliding", "rolling_3", "rolling_2", "twisting"])
    active = dec["active"].values.copy()
    active[4] = False
    active[5, :-1] = active[5, 1:]  # another count of active contacts
    dec["active"] = (("time", "contact"), active)
    for name in ("sliding", "rolling_3", "rolling_2", "twisting", "normal"):
        v = dec[name]
        dec[name] = v.where(dec["active"] if v.ndim == 2 else dec["active"].expand_dims(i=v["i"], axis=-1))
    dec["sliding"][2, :20] = 0.0
    dec["rolling_3"][2, :10] = 0.0
    dec["rolling_2"][3, :15, 1] = np.nan
    return dec.load()


_OPTIONS = {
    "default": {"histograms": True},
    "motions-ratio": {"motions": ["sliding", "rolling_3", "rolling_2", "twisting"], "threshold": 0.3, "ratio": 2.0},
    "rolling_2-absolute": {"rolling": "rolling_2", "relative_to": None, "threshold": 1e-3, "histograms": True,
                           "fabric": False, "bins": [0.0, 0.1, 1.0, 10.0]},
    "given-rate": {"relative_to": 2e-3, "histograms": True},
}
_CHUNKS = {"numpy": None, "dask": {"time": 5, "contact": 64}, "dask-19-contact-blocks": {"time": 12, "contact": 16}}


@pytest.mark.parametrize("chunks, options", [
    *[("numpy", o) for o in _OPTIONS],
    ("dask", "rolling_2-absolute"), ("dask", "given-rate"),
    ("dask-19-contact-blocks", "default"), ("dask-19-contact-blocks", "motions-ratio"),
])
def test_one_pass_summary_is_the_composed_one_bit_for_bit(hard_motions, chunks, options):
    """The fused two-pass summary gives the composed analyses' numbers exactly: every
    variable, coordinate and attribute (xr.testing.assert_identical), on numpy input and on
    dask input whose contact blocks are reduced by a tree of two levels (19 > 16 blocks)."""
    dec = hard_motions if chunks == "numpy" else hard_motions.chunk(_CHUNKS[chunks])
    got = pipeline.summary_dataset(dec, **_OPTIONS[options])
    want = _composed(dec, **_OPTIONS[options])
    want = want.drop_vars([c for c in want.coords if "contact" in want[c].dims])
    got, want = dask.compute(got, want)
    got.attrs = want.attrs = {}
    xr.testing.assert_identical(got, want)
    assert np.isnan(got["fraction"].isel(time=4)).all() and got["n_classified"][4] == 0


@pytest.mark.parametrize("planar", [False, True], ids=["3D", "2D"])
def test_one_pass_summary_without_active_is_the_composed_one(planar):
    """Without ``active``: contacts count where sliding is defined (fractions, means) and
    where the normals are finite (fabric), as in the composed path; 2D and 3D."""
    dec = fabric.decompose(random_contacts(6, 200, planar=planar, seed=4), ["sliding", "rolling_3"])
    dec = dec.drop_vars([v for v in ("active",) if v in dec])
    for d in (dec, dec.chunk({"time": 4, "contact": 30})):
        got, want = dask.compute(pipeline.summary_dataset(d, histograms=True), _composed(d, histograms=True))
        want = want.drop_vars([c for c in want.coords if "contact" in want[c].dims])
        got.attrs = want.attrs = {}
        xr.testing.assert_identical(got, want)


def _same_bits(got: xr.Dataset, want: xr.Dataset) -> None:
    """assert_identical, and more: the variables in the same order, each one's bytes the same
    (-0 against 0, NaN payloads)."""
    xr.testing.assert_identical(got, want)
    assert list(got.variables) == list(want.variables)
    for name, var in want.variables.items():
        assert got.variables[name].values.tobytes() == var.values.tobytes(), name


def _planar_motions():
    ds = random_contacts(10, 200, planar=True, seed=7)
    ds["active"] = (("time", "contact"), np.random.default_rng(7).random((10, 200)) > 0.1)
    for name, var in ds.data_vars.items():
        if var.dims[:2] == ("time", "contact") and var.dtype.kind == "f":
            ds[name] = var.where(ds["active"] if var.ndim == 2 else ds["active"].expand_dims(i=var["i"], axis=-1))
    dec = fabric.decompose(ds, ["sliding", "rolling_3", "rolling_2"])
    dec["sliding"][1, :30] = 0.0
    return dec


def _wall_motions():
    from fabric.io import read_yade

    here = os.path.join(os.path.dirname(__file__), "data", "yade", "walls", "walls_*.npz")
    ds = read_yade(here).isel(time=slice(0, 8))
    assert bool(ds["q_is_wall"].any())
    return fabric.decompose(ds, ["sliding", "rolling_3", "rolling_2", "twisting"])


_BLOCKS = {
    "2D-sliding-only": (_planar_motions, {"motions": ["sliding"], "histograms": True, "bins": [0.0, 0.5, 2.0]}),
    "2D-rolling_2": (_planar_motions, {"rolling": "rolling_2", "motions": ["sliding", "rolling_3"], "fabric": False}),
    "walls": (_wall_motions, {"motions": ["sliding", "twisting", "rolling_2"], "histograms": True,
                              "bins": [1e-2, 1.0, 1e2], "threshold": 0.2}),
    "no-contacts": (lambda: _wall_motions().isel(contact=slice(0, 0)), {"histograms": True}),
}


@pytest.mark.parametrize("case", _BLOCKS)
def test_the_numpy_and_dask_summaries_are_the_composed_one_bit_for_bit(case):
    """The one-pass summary of an in-memory block (numpy throughout, the dataset built at
    once) and of dask input (one finishing task per time chunk) have the composed path's
    bytes, variables and attributes, in its order: 2D, walls, a subset of motions, custom
    bins, no fabric, a history without contacts."""
    make, options = _BLOCKS[case]
    dec = make()
    want = _composed(dec, **dict(options))
    want = want.drop_vars([c for c in want.coords if "contact" in want[c].dims])
    got = pipeline.summary_dataset(dec, **options)
    got.attrs = want.attrs = {}
    _same_bits(got, want)
    if dec.sizes["contact"] == 0:
        assert np.isnan(got["fraction"]).all() and (got["n_classified"] == 0).all()
        return
    lazy = dec.chunk({"time": 3, "contact": max(1, dec.sizes["contact"] // 3)})
    got = pipeline.summary_dataset(lazy, **options)
    finishing = {k for k in got.__dask_graph__() if isinstance(k, tuple) and k[0].startswith("finish_block-")}
    assert len(finishing) == len(lazy.chunks["time"])  # one task per time chunk after the sums
    want = _composed(lazy, **dict(options))
    want = want.drop_vars([c for c in want.coords if "contact" in want[c].dims])
    got, want = dask.compute(got, want)
    got.attrs = want.attrs = {}
    _same_bits(got, want)


def test_one_pass_kernels_match_numpy():
    """The fused path's numba kernels against numpy's own: row medians (numpy.nanmedian, odd
    and even counts, ties, NaN rows, the < 600 and >= 600 paths; of a whole array and of its
    blocks along contacts) and vector norms."""
    from fabric.analyses import summary as _summary

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 4, 599, 600, 601, 1000):
        x = rng.uniform(size=(20, n))
        x[rng.uniform(size=x.shape) < 0.3] = np.nan
        x[3] = np.nan
        x[5] = np.round(x[5] * 4) / 4
        with np.errstate(all="ignore"), pytest.warns(RuntimeWarning, match="All-NaN"):
            want = np.nanmedian(x, axis=1)
        np.testing.assert_array_equal(_summary._row_medians(x), want)
        np.testing.assert_array_equal(_summary._row_medians(np.array_split(x, 3, axis=1)), want)  # as blocks
    v = rng.standard_normal((3, 50, 3)) * np.exp(rng.uniform(-30, 30, (3, 50, 3)))
    v[0, 0, 1] = np.nan
    active = rng.uniform(size=(3, 50)) < 0.8
    want = np.where(active, np.sqrt((v * v).sum(-1)), np.nan)
    np.testing.assert_array_equal(_summary._norms(active, v, True), want)
    sq = np.where(np.isnan(v * v), 0.0, v * v)
    np.testing.assert_array_equal(_summary._norms(active, v, True, skipna=True),
                                  np.where(active, np.sqrt(sq.sum(-1)), np.nan))


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 136, 300, 1000, 4096, 4097, 70001])
def test_the_second_pass_sums_in_numpys_order(n):
    """The fused second pass's NaN-as-0 sum of a row is numpy.sum's of the NaN-zeroed row,
    bit for bit (numpy's pairwise order: leaves of <= 128 values, 8 accumulators), for sizes
    around each of its branches; wide-ranging magnitudes make another order show."""
    from fabric.analyses import summary as _summary

    rng = np.random.default_rng(n)
    x = rng.standard_normal((3, n)) * np.exp(rng.uniform(-20, 20, (3, n)))
    x[rng.uniform(size=x.shape) < 0.2] = np.nan
    x[1, : min(n, 3)] = -0.0
    want = np.sum(np.where(np.isnan(x), 0.0, x), axis=1)
    got = np.array([_summary._pairwise_sum(row) for row in x])
    np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
    if n > 128:  # (the check can fail: a plain left fold gives other bits here)
        assert not np.array_equal(np.array([sum(np.nan_to_num(row), 0.0) for row in x]), want)


def test_options_the_one_pass_does_not_cover_take_the_composed_path(hard_motions):
    from fabric.analyses import summary as _summary

    assert not _summary.covers(hard_motions, "rolling_3", ("sliding",), {"increments": True})
    assert not _summary.covers(hard_motions, "rolling_3", ("sliding",), {"relative_to": "median_motion"})
    assert not _summary.covers(hard_motions, "rolling_1", ("sliding",), {})
    assert not _summary.covers(hard_motions.astype(np.float32), "rolling_3", ("sliding",), {})
    got = pipeline.summary_dataset(hard_motions, relative_to="median_motion")
    frac = rolling_sliding.fractions(hard_motions, relative_to="median_motion")
    np.testing.assert_array_equal(got["fraction"].values, frac.values)


def test_lazy_until_written(sample_archive):
    ds = open_archive(sample_archive, chunks=pipeline.choose_chunks(sample_archive))
    with dask.config.set(scheduler=_forbid_compute):
        res = pipeline.summary_dataset(ds, list(fabric.ALL_MOTIONS), histograms=True)
    assert all(isinstance(v.data, dask.array.Array) for v in res.data_vars.values())
    assert res["fraction"].dims == ("time", "motion") and res["fabric_normal"].dims == ("time", "i", "j")


def test_failure_leaves_the_previous_file(sample_archive, tmp_path):
    out = tmp_path / "out.nc"
    out.write_bytes(b"previous")
    with pytest.raises(ValueError, match="unknown motions"):
        pipeline.decompose_archive(sample_archive, out, ["spinning"], progress=False)
    with pytest.raises(fabric.ContractError):  # fails inside a task, mid-run
        ds = load_sample()
        ds["normal"] = ds["normal"] * 1.5
        bad = to_archive(ds, tmp_path / "bad.nc")
        pipeline.decompose_archive(bad, out, progress=False)
    assert out.read_bytes() == b"previous"
    assert not list(tmp_path.glob(".out.nc.fabric-tmp-*"))


# ------------------------------------------------------------------------ bounded memory
def test_peak_memory_depends_on_the_chunks_not_the_history(tmp_path):
    """192 snapshots x 2048 contacts (~80 MB in, ~90 MB out, 10x the budget): decompose
    all motions and summarize with an 8 MiB budget; the peak RSS of the process
    (ru_maxrss) grows by little over that of the same run on a history half as long
    (measured: 416 MiB after 96 snapshots, 432 after 192, 444 after 384: allocator
    creep, not the history; 8 MiB tasks, a 7 MiB writer block).

    The process is started through ``sh`` (which forks it): Linux keeps ``ru_maxrss``
    across exec, so a child exec'd straight from pytest would start with pytest's. A 16-snapshot
    run comes first: since ``import fabric`` imports its modules on first use (session 6), the
    first and second runs each add ~30 MiB whatever their lengths (imports, caches: 96 -> 192
    snapshots and 192 -> 384 alike), and the history's own share shows only after them
    (16, 96, 192 snapshots: 261, 315, 322 MiB)."""
    big = to_archive(_history(192, 2048, seed=7), tmp_path / "long.nc")
    small = to_archive(_history(96, 2048, seed=3), tmp_path / "short.nc")
    warm = to_archive(_history(16, 2048, seed=5), tmp_path / "warm.nc")
    script = textwrap.dedent(f"""
        import json, resource
        from fabric import pipeline
        def peak(): return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        for a in ({str(warm)!r}, {str(small)!r}, {str(big)!r}):
            if a == {str(big)!r}:
                base = peak()
            pipeline.decompose_archive(a, a + ".motions.nc", memory_budget="8MiB", progress=False)
            pipeline.summarize(a + ".motions.nc", a + ".summary.nc", motions=None, memory_budget="8MiB",
                               histograms=True, progress=False)
        print(json.dumps({{"base": base, "peak": peak()}}))
    """)
    proc = subprocess.run(["/bin/sh", "-c", '"$0" -c "$1"; exit $?', sys.executable, script],
                          capture_output=True, text=True, timeout=900)  # hang guard (120 s timed out under load)
    assert proc.returncode == 0, proc.stderr
    rss = json.loads(proc.stdout.strip().splitlines()[-1])
    growth = rss["peak"] - rss["base"]
    data = big.stat().st_size + Path(str(big) + ".motions.nc").stat().st_size
    print(f"peak RSS {rss['peak'] / 2**20:.0f} MiB, growth {growth / 2**20:.0f} MiB; archives {data / 2**20:.0f} MiB")
    assert growth < 40 << 20, growth
    out = open_archive(str(big) + ".motions.nc")
    assert out.sizes == {"time": 192, "contact": 2048, "i": 3}


# ------------------------------------------------------------------------ distributed
def test_tasks_carry_no_compiled_kernel_by_value(sample_archive):
    """What a worker process (distributed, dask's processes scheduler) unpickles names the
    library's functions by module, so that it calls the module's kernels, loaded from
    numba's disk cache. A numba kernel pickled by value (the global of a lambda or a
    closure) is rebuilt there without the cache and compiled in every worker: the summary's
    row medians cost each cluster worker ~10 s of CPU so. Every task of decompose and of
    the summary, all motions, and of the anisotropy coefficients."""
    import cloudpickle

    ds = open_archive(sample_archive, chunks={"time": 16, "contact": 256})
    summary = pipeline.summary_dataset(fabric.decompose(ds), list(fabric.ALL_MOTIONS), histograms=True)
    coefficients = fabric.analyses.anisotropy_coefficients(fabric.decompose(ds))  # (its kernel was a closure)
    graph = {**summary.__dask_graph__(), **coefficients.__dask_graph__()}
    carried = sorted(str(key) for key, task in graph.items() if b"CPUDispatcher" in cloudpickle.dumps(task))
    assert len(graph) > 100 and not carried, carried


def test_cluster_gives_the_same_results_as_threads(sample_archive, dask_cluster, tmp_path):
    """The embedded history in blocks of one file chunk (16 snapshots x 256 contacts: 2 x 2
    blocks), decomposed and summarised on the cluster and on threads: bit for bit (the
    size does not matter to this; the kill tests below run the 64 x 4096 archive)."""
    address = dask_cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    blocks = {"time": 16, "contact": 256}
    for where in ("threads", address):
        tag = "t" if where == "threads" else "c"
        pipeline.decompose_archive(sample_archive, tmp_path / f"{tag}.motions.nc", chunks=blocks, scheduler=where,
                                   progress=False)
        pipeline.summarize(tmp_path / f"{tag}.motions.nc", tmp_path / f"{tag}.summary.nc", histograms=True,
                           motions=list(fabric.ALL_MOTIONS), chunks=blocks, scheduler=where, progress=False)
    sizes = open_archive(sample_archive).sizes
    assert sizes["time"] > 16 and sizes["contact"] > 256  # more than one block along both dims
    _equal(open_archive(tmp_path / "t.motions.nc").load(), open_archive(tmp_path / "c.motions.nc").load())
    _equal(open_archive(tmp_path / "t.summary.nc").load(), open_archive(tmp_path / "c.summary.nc").load())


def _kill_a_worker_mid_run(proc, client):
    """SIGKILL one worker process while it has tasks; True if it was killed mid-run."""
    pids = client.run(os.getpid)
    deadline = time.monotonic() + 600  # a loaded machine may take minutes to start the run (numba compiles)
    while time.monotonic() < deadline and proc.poll() is None:
        busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("allowed", [3, 0], ids=["retried", "fails-cleanly"])
def test_killed_worker_never_leaves_a_partial_file(big_archive, big_reference, dask_client, tmp_path, allowed):
    reference = big_reference
    previous = to_archive(load_sample(), tmp_path / "previous.nc")
    out = tmp_path / "out.nc"
    shutil.copyfile(previous, out)
    with allowed_failures(dask_client, allowed):  # the shared cluster; its nanny restarts the killed worker
        proc = subprocess.Popen(FABRIC + ["decompose", str(big_archive), "-o", str(out), "--memory-budget",
                                          "16MiB", "--scheduler", dask_client.scheduler.address],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        killed = _kill_a_worker_mid_run(proc, dask_client)
        _, err = proc.communicate(timeout=900)
    assert killed, "the run ended before a worker could be killed"
    if proc.returncode == 0:  # dask recomputed what the lost worker held
        _equal(open_archive(out).load(), open_archive(reference).load())
    else:
        assert "was not written" in err, err
        assert out.read_bytes() == previous.read_bytes()
    assert not list(tmp_path.glob(".out.nc.fabric-tmp-*"))
    if allowed == 3:
        assert proc.returncode == 0, err
    print(f"allowed-failures={allowed}: rc={proc.returncode}; {err.strip().splitlines()[-1]}")


def test_killed_client_leaves_the_previous_file(big_archive, tmp_path):
    out = tmp_path / "out.nc"
    previous = to_archive(load_sample(), tmp_path / "previous.nc")
    shutil.copyfile(previous, out)
    proc = subprocess.Popen(FABRIC + ["decompose", str(big_archive), "-o", str(out), "--memory-budget", "4MiB",
                                      "--no-progress"])
    deadline = time.monotonic() + 600
    while not list(tmp_path.glob(".out.nc.fabric-tmp-*")) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert out.read_bytes() == previous.read_bytes()
    # the next run removes the dead writer's temporary and completes
    pipeline.decompose_archive(big_archive, out, ["sliding"], progress=False)
    assert set(open_archive(out).data_vars) >= {"sliding", "active"}
    assert not list(tmp_path.glob(".out.nc.fabric-tmp-*"))


# ------------------------------------------------------------------------ CLI
def test_cli_end_to_end_on_a_cluster(sample, sample_archive, dask_cluster, tmp_path, capsys):
    """The commands in this process (``fabric.cli.main``; the console script itself:
    test_demo, the kill tests above)."""
    from fabric.cli import main

    motions = tmp_path / "motions.nc"
    summary = tmp_path / "summary.nc"
    assert main(["decompose", str(sample_archive), "-o", str(motions), "--motions", "sliding,rolling_3",
                 "rolling_1", "--scheduler", dask_cluster.scheduler_address, "--memory-budget", "4MiB",
                 "--progress"]) == 0  # into a captured stream: lines, only when asked
    err = capsys.readouterr().err
    assert "dashboard" in err and "block 2/2" in err
    assert main(["summarize", str(motions), "-o", str(summary), "--histograms", "--rolling",
                 "rolling_1", "--threshold", "0.2"]) == 0
    err = capsys.readouterr().err
    # not a terminal, by default: no progress (no redrawn bar in a file), the closing line only
    assert "\r" not in err and "block" not in err and "wrote" in err
    got = open_archive(summary).load()
    dec = fabric.decompose(sample, ["sliding", "rolling_1"])
    frac = rolling_sliding.fractions(dec, rolling="rolling_1", threshold=0.2)
    np.testing.assert_array_equal(got["fraction"].values, frac.values)
    assert "ratio_fraction" in got
    assert main(["summarize", str(tmp_path / "missing.nc"), "-o", str(summary)]) == 1
    assert "missing.nc" in capsys.readouterr().err
    assert summary.exists()


def test_cli_registers_both_commands():
    from fabric.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["summarize", "a.nc", "-o", "b.nc", "--scheduler", "processes", "--chunks",
                              "time=32,contact=512"])
    assert args.chunks == {"time": 32, "contact": 512} and args.scheduler == "processes"
    args = parser.parse_args(["decompose", "a.nc", "-o", "b.nc", "--motions", "sliding", "rolling_3"])
    assert args.func is not None and args.motions == ["sliding", "rolling_3"]
