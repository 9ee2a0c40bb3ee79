"""The snapshot-stride accuracy study (``benchmarks/stride.py``) on the dense YADE history.

Pins what the chart ``docs/stride_accuracy.png`` rests on: stride 1 is the reference
(every error exactly 0), subsampling never changes an instantaneous class, the window
classification is the library's ``classify(..., increments=True)`` rule, and the
increment-based errors grow with the stride on the every-step history, except those of the
configuration increments, which keep the classes up to the whole history (issue 17).
"""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest

from fabric.analyses import rolling_sliding as rs

ROOT = Path(__file__).resolve().parents[1]
DENSE = ROOT / "tests" / "data" / "yade" / "dense"
W = 32
STARTS = range(0, 32, 4)
# not errors against stride 1: a count, and the configuration increments against the rates
NOT_ERRORS = ("cfg_persisting", "cfg_persisting_max", "cfg_vs_rates_changed", "cfg_vs_rates_changed_max")


@pytest.fixture(scope="module")
def stride():
    spec = importlib.util.spec_from_file_location(
        "stride_benchmark", ROOT / "benchmarks" / "stride.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def dense(stride):
    if not DENSE.is_dir():
        pytest.skip("dense YADE fixture not present")
    return stride.load(str(DENSE / "dense_*.npz"))


@pytest.fixture(scope="module")
def table(stride, dense):
    return stride.stride_table(dense, W, (1, 2, 4, 8, 16), starts=STARTS)


def test_stride_one_is_the_reference(stride, dense, table):
    for o in (0, 13, 31):
        ref = stride.window_metrics(dense, o, W, 1)
        err = stride.window_metrics(dense, o, W, 1, ref)
        assert all(v == 0 for k, v in err.items() if k not in NOT_ERRORS), err
    assert all(
        v == 0
        for k, v in table[1].items()
        if k not in ("snapshots_per_1e4_steps", "a_change_true_rms") + NOT_ERRORS
    )
    assert table[1]["snapshots_per_1e4_steps"] == 1e4  # one snapshot per step


def test_subsampling_keeps_instantaneous_classes(dense):
    idx = list(range(3, dense["n_snapshots"], 8))
    sub = rs.classify(dense["out"].isel(time=idx)).values
    np.testing.assert_array_equal(sub, dense["classes"][idx])


def test_window_rule_is_the_library_increment_rule(stride, dense):
    stride.check_window_rule(dense, 0, W)
    stride.check_window_rule(dense, 20, 16)
    # and a kept window of every step integrates exactly what the per-step trapezoids add up to
    win = stride.window_increments(dense["out"], range(5, 5 + W + 1))
    v, t = dense["out"]["sliding"].values[5 : 5 + W + 1], dense["t"][5 : 5 + W + 1]
    steps = 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None, None]
    np.testing.assert_allclose(win["sliding"].values[0], steps.sum(0), rtol=1e-12, atol=0)


def test_increment_errors_grow_with_the_stride(table):
    strides = (2, 4, 8, 16)
    for key in ("inc_changed", "inc_sliding_err", "inc_rolling_err", "a_interp_rms", "a_mean"):
        values = [table[s][key] for s in strides]
        assert all(a < b for a, b in itertools.pairwise(values)), (key, values)
    # every other step: under 1 % of the contacts change class; every 16 steps (about one
    # period of the contact vibration): the window increments are as large as they are wrong
    assert table[2]["inc_changed"] < 0.01
    assert table[16]["inc_changed"] > 0.1
    assert table[2]["inc_sliding_err"] < 0.02
    assert table[16]["inc_sliding_err"] > 0.5
    # the window-mean fraction of instantaneous classes is far less sensitive than the
    # classes of the increments
    assert table[16]["inst_fraction"] < table[16]["inc_fraction"]


def test_configuration_increments_keep_the_classes_at_coarse_strides(stride, dense, table):
    # issue 17: from the configurations at the kept snapshots, fewer than 1 % of the
    # persisting contacts change class at a stride of 16 steps (the trapezoid of the rates:
    # over 10 %, above), and over the whole history (64 steps) as one interval
    assert table[16]["cfg_persisting"] > 300  # of ~335 contacts
    assert table[16]["cfg_changed_max"] < 0.01
    assert table[16]["inc_changed"] > 0.1
    whole = stride.stride_table(dense, 64, (1, 16, 64), starts=[0])
    assert whole[64]["cfg_persisting"] > 300
    assert whole[64]["cfg_changed"] < 0.01
    assert whole[64]["inc_changed"] > 0.1
