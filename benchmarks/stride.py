"""How often to write snapshots: error of the science against the snapshot stride.

Run: ``python benchmarks/stride.py`` (about half a minute). Writes
``docs/stride_accuracy.png`` and ``benchmarks/results/stride_accuracy.md``.

Data: the DENSE YADE history ``tests/data/yade/dense/`` (65 snapshots written at EVERY
timestep of the periodic simple shear, 150 spheres, ~335 contacts; recorder v3, with
orientations) with strides 1, 2, 4, 8, 16, 32 steps (and the whole history, 64 steps, as
one window at the strides 1, 2, ..., 64), and the embedded sample
``fabric/data/yade-shear`` (20 snapshots every 508 steps, shear strain 0.0021 per snapshot) with strides 1, 2, 4, 8 snapshots for a
longer strain window. Every error is against stride 1 of the same history (the dense
history's stride 1 is the truth up to the engine's own time step; the sample's stride 1
is 508 steps and is NOT converged, see the dense result).

What is measured, on windows of W intervals of the stride-1 record (dense: W = 32 steps,
every start 0..32; sample: W = 8 snapshots = 4064 steps, every start 0..11). For a
stride s the user has the snapshots o, o + s, ..., o + W of a window starting at o:

Instantaneous rates (``classify(out)``). Subsampling does not change the class of a
contact at a snapshot that is kept, so the per-snapshot value has no error; what a user
reports is an average over the window, and that is what changes:

* ``inst_fraction``: |window-mean rolling fraction (trapezoid over the kept snapshots)
  minus the stride-1 mean|;
* ``inst_share_rms``: RMS over contacts (those classified at every step of the window)
  of the error of each contact's share of the window spent rolling.

Increments (the classification the literature uses): the rolling_3 and sliding rate
VECTORS are integrated over the whole window with the trapezoid rule from the kept
snapshots (the rule ``fractions(..., increments=True)`` uses per interval), and each
contact active at every kept snapshot is classified by ``classify`` on these window
increments (threshold 10 % of the median sliding increment, as by default); checked to
equal ``classify(out.isel(time=[o, o + W]), increments=True)`` when s = W:

* ``inc_fraction``: |rolling fraction of the window increments - stride 1|;
* ``inc_changed``: share of the contacts (classified at either stride) whose class
  differs from stride 1 (including a contact that one of them cannot classify);
* ``inc_sliding_err``, ``inc_rolling_err``: median over contacts of
  |dv_s - dv_1| / |dv_1| for the sliding and rolling_3 increment vectors;
* ``naive_fraction``: what a user gets by averaging ``fractions(sub, increments="rates")``
  over the kept intervals (each interval = one stride) against the same average at
  stride 1. This is not a sampling error alone: the increment it classifies gets longer
  with the stride (and motions that reverse cancel), so it is a different quantity.

Configuration increments (``fabric.analyses.configuration_increments``: from the positions
and orientations at the two ends of each interval, not from the rates; histories with
``orientation`` only). The rolling_3 and sliding increments of the W / s kept intervals
are summed (vectors, lab frame) into the window increment of each contact that persists
over every kept interval, and classified as above; checked to equal
``classify(out.isel(time=[o, o + W]), increments="configuration")`` when s = W. Against
the same at stride 1 (the sum of the one-step configuration increments), over the
contacts classified at both strides (``cfg_persisting``, mean count):

* ``cfg_changed``: share of those contacts whose class differs from stride 1;
* ``cfg_fraction``: |rolling fraction - stride 1| (over every contact classified at each
  stride, so it includes the contacts that close and reopen between kept snapshots);
* ``cfg_sliding_err``, ``cfg_rolling_err``: median |dv_s - dv_1| / |dv_1|;
* ``cfg_vs_rates_changed``: share of those contacts whose class differs from that of
  the trapezoid of the rates at stride 1 (the two every-step references; the recorded
  rates are YADE's leapfrog values, half a step off the snapshot instant).

Fabric anisotropy ``a`` of the contact normals (``anisotropy(fabric_tensor(ds))``,
Rothenburg-Bathurst/Ouadfel-Rothenburg a = sqrt(3/2 A:A), A = 15/2 dev<n n>):

* ``a_interp_rms``: RMS error of a at the instants that are NOT kept, linearly
  interpolated between kept snapshots (the instantaneous value at a kept one is exact);
* ``a_mean``: |window-mean of a (trapezoid over the kept snapshots) - stride 1|;
* ``a_change_rms``: RMS error of the change of a over a span of W/2 that starts at ANY
  instant (ends interpolated); over a window whose ends are kept the change is exact at
  every stride. Scale: ``a_change_true_rms``, the RMS true change over such spans.

Storage: the snapshots kept per 10^4 steps (10^4 / stride) and their size with the
dense fixture's ``fields="kinematics"`` files (bodies, cell, contact topology).
"""

from __future__ import annotations

import argparse
import datetime
import sys
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

import fabric
import fabric.data
from fabric.analyses import rolling_sliding as rs
from fabric.cautions import SparseIncrementsWarning
from fabric.analyses.increments import configuration_increments
from fabric.analyses.tensors import anisotropy, fabric_tensor

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DENSE = ROOT / "tests" / "data" / "yade" / "dense"
DENSE_STRIDES = (1, 2, 4, 8, 16, 32)
WHOLE_STRIDES = (1, 2, 4, 8, 16, 32, 64)  # the whole dense history (64 steps) as one window
SAMPLE_STRIDES = (1, 2, 4, 8)
ROLLING, SLIDING = rs.ROLLING, rs.SLIDING
_trapz = getattr(np, "trapezoid", None) or np.trapz


# ----------------------------------------------------------------------------- data
def load(pattern: str) -> dict:
    """Read a YADE history, decompose sliding and rolling_3, classify the rates, and
    compute the contact-normal anisotropy per snapshot."""
    ds = fabric.io.read_yade(pattern)
    out = fabric.decompose(ds, motions=["sliding", "rolling_3"])
    classes = rs.classify(out)
    frac = rs.fractions(out, classes=classes).sel(motion="rolling")
    a = anisotropy(fabric_tensor(ds))
    files = sorted(Path(pattern).parent.glob(Path(pattern).name))
    return {
        "ds": ds,
        "out": out,
        "classes": classes.values,
        "frac": frac.values,
        "a": a.values,
        "t": ds["time"].values,
        "step": ds["step"].values,
        "bytes_per_snapshot": float(np.mean([f.stat().st_size for f in files])),
        "n_snapshots": ds.sizes["time"],
        "n_contacts": ds["active"].sum("contact").values,
    }


def rate_correlation(h: dict, lags) -> dict:
    """Correlation of the sliding and rolling_3 rate vectors at a lag, over the contacts
    active throughout: sum(v(t) . v(t + lag)) / sqrt(sum |v(t)|^2 sum |v(t + lag)|^2)."""
    act = h["ds"]["active"].values.all(0)
    res = {}
    for name in ("sliding", "rolling_3"):
        v = h["out"][name].values[:, act]
        res[name] = {}
        for lag in lags:
            x, y = v[:-lag], v[lag:]
            res[name][lag] = float((x * y).sum() / np.sqrt((x * x).sum() * (y * y).sum()))
    return res


# ----------------------------------------------------------------------------- window
def window_increments(out: xr.Dataset, idx) -> xr.Dataset:
    """The rolling_3 and sliding increments over a window, integrated with the trapezoid
    rule from the snapshots ``idx`` only, as a one-'time' dataset that ``classify`` reads
    (NaN for a contact not active at every kept snapshot)."""
    sub = out.isel(time=list(idx))
    t = sub["time"].values
    act = sub["active"].values.all(axis=0)
    data = {}
    for name in ("sliding", "rolling_3"):
        v = sub[name].values  # (time, contact, i), NaN where inactive
        inc = _trapz(v, t, axis=0)
        inc[~act] = np.nan
        data[name] = (("time", "contact", "i"), inc[None])
    data["active"] = (("time", "contact"), act[None])
    return xr.Dataset(data, coords={"time": [0.5 * (t[0] + t[-1])], "i": out["i"].values})


def window_classes(out: xr.Dataset, idx) -> tuple[np.ndarray, dict]:
    win = window_increments(out, idx)
    return rs.classify(win).values[0], {k: win[k].values[0] for k in ("sliding", "rolling_3")}


def interval_configuration_increments(h: dict, s: int, phase: int) -> dict:
    """Configuration increments (``fabric.analyses.configuration_increments``, from the
    positions and orientations at the two ends) of rolling_3 and sliding over every
    interval of the snapshots ``phase, phase + s, ...``, cached in ``h``: (interval,
    contact, i) arrays, NaN where the contact does not persist over the interval."""
    cache = h.setdefault("_config", {})
    if (s, phase) not in cache:
        ci = configuration_increments(h["ds"].isel(time=list(range(phase, h["n_snapshots"], s))))
        cache[s, phase] = {k: ci[f"{k}_increment"].values for k in ("sliding", "rolling_3")}
    return cache[s, phase]


def window_configuration_classes(h: dict, o: int, W: int, s: int) -> tuple[np.ndarray, dict]:
    """Classes of the configuration increments over the window [o, o + W] from the
    snapshots kept every s: the interval increments (vectors, lab frame) summed over the
    W / s kept intervals, classified as ``window_increments`` are (NaN, so -1, for a
    contact that does not persist over every kept interval)."""
    per = interval_configuration_increments(h, s, o % s)
    k0 = (o - o % s) // s
    inc = {k: v[k0:k0 + W // s].sum(axis=0) for k, v in per.items()}  # NaN propagates
    act = np.isfinite(inc["sliding"]).all(-1) & np.isfinite(inc["rolling_3"]).all(-1)
    win = xr.Dataset(
        {k: (("time", "contact", "i"), v[None]) for k, v in inc.items()}
        | {"active": (("time", "contact"), act[None])},
        coords={"time": [0.5 * (h["t"][o] + h["t"][o + W])], "i": h["out"]["i"].values},
    )
    return rs.classify(win).values[0], inc


def _rolling_share(codes: np.ndarray) -> float:
    ok = codes >= 0
    return float((codes[ok] == ROLLING).mean()) if ok.any() else np.nan


def _median_rel(v: np.ndarray, ref: np.ndarray) -> float:
    err = np.linalg.norm(v - ref, axis=-1)
    size = np.linalg.norm(ref, axis=-1)
    ok = np.isfinite(err) & (size > 0)
    return float(np.median(err[ok] / size[ok])) if ok.any() else np.nan


def window_metrics(h: dict, o: int, W: int, s: int, ref: dict | None = None) -> dict:
    """All the window measures for the window [o, o + W] at stride s; ``ref`` (the same
    at stride 1) turns values into errors."""
    if W % s:
        raise ValueError(f"stride {s} does not divide the window {W}")
    idx = np.arange(o, o + W + 1, s)
    full = np.arange(o, o + W + 1)
    t, T = h["t"], h["t"][o + W] - h["t"][o]
    codes = h["classes"][
        idx
    ]  # instantaneous classes at the kept snapshots (unchanged by subsampling)
    steady = (h["classes"][full] >= 0).all(
        axis=0
    )  # contacts classified at every step of the window
    share = _trapz((codes[:, steady] == ROLLING).astype(float), t[idx], axis=0) / T
    inc_codes, inc = window_classes(h["out"], idx)
    if "orientation" in h["ds"]:
        cfg_codes, cfg = window_configuration_classes(h, o, W, s)
    else:  # a history recorded without orientations: no configuration increments
        cfg_codes = np.full_like(inc_codes, -1)
        cfg = {k: np.full_like(v, np.nan) for k, v in inc.items()}
    with warnings.catch_warnings():  # the study measures sparse increments on purpose
        warnings.simplefilter("ignore", SparseIncrementsWarning)
        naive = rs.fractions(h["out"].isel(time=list(idx)), increments="rates").sel(motion="rolling").values
    a_sub = h["a"][idx]
    a_interp = np.interp(t[full], t[idx], a_sub)
    val = {
        "inst_fraction": float(_trapz(h["frac"][idx], t[idx]) / T),
        "inst_share": share,
        "inc_fraction": _rolling_share(inc_codes),
        "inc_codes": inc_codes,
        "inc": inc,
        "cfg_codes": cfg_codes,
        "cfg": cfg,
        "naive_fraction": float(np.nanmean(naive)),
        "a_mean": float(_trapz(a_sub, t[idx]) / T),
        "a_interp": a_interp,
    }
    if ref is None:
        return val
    either = (inc_codes >= 0) | (ref["inc_codes"] >= 0)
    both = (cfg_codes >= 0) & (ref["cfg_codes"] >= 0)  # persisting at both strides
    dropped = ~np.isin(full, idx)
    return {
        "inst_fraction": abs(val["inst_fraction"] - ref["inst_fraction"]),
        "inst_share_rms": float(np.sqrt(np.mean((val["inst_share"] - ref["inst_share"]) ** 2))),
        "inc_fraction": abs(val["inc_fraction"] - ref["inc_fraction"]),
        "inc_changed": float((inc_codes[either] != ref["inc_codes"][either]).mean()),
        "inc_sliding_err": _median_rel(inc["sliding"], ref["inc"]["sliding"]),
        "inc_rolling_err": _median_rel(inc["rolling_3"], ref["inc"]["rolling_3"]),
        "cfg_changed": float((cfg_codes[both] != ref["cfg_codes"][both]).mean()) if both.any() else np.nan,
        "cfg_fraction": abs(_rolling_share(cfg_codes) - _rolling_share(ref["cfg_codes"])),
        "cfg_sliding_err": _median_rel(cfg["sliding"], ref["cfg"]["sliding"]),
        "cfg_rolling_err": _median_rel(cfg["rolling_3"], ref["cfg"]["rolling_3"]),
        "cfg_persisting": int(both.sum()),
        "cfg_vs_rates_changed": float((cfg_codes[both] != ref["inc_codes"][both]).mean()) if both.any() else np.nan,
        "naive_fraction": abs(val["naive_fraction"] - ref["naive_fraction"]),
        "a_mean": abs(val["a_mean"] - ref["a_mean"]),
        "a_interp_sq": float(np.sum((a_interp - h["a"][full])[dropped] ** 2)),
        "a_interp_n": int(dropped.sum()),
    }


def anisotropy_change(h: dict, s: int, span: int) -> tuple[float, float]:
    """RMS error of the change of a over ``span`` steps starting at any instant, from
    snapshots kept every ``s`` (every phase), ends linearly interpolated; and the RMS
    true change."""
    t, a = h["t"], h["a"]
    n = len(t)
    errs, true = [], []
    for phase in range(s):
        kept = np.arange(phase, n, s)
        lo, hi = kept[0], kept[-1]
        ai = np.interp(t, t[kept], a[kept])
        for u in range(lo, hi - span + 1):
            errs.append((ai[u + span] - ai[u]) - (a[u + span] - a[u]))
            true.append(a[u + span] - a[u])
    return float(np.sqrt(np.mean(np.square(errs)))), float(np.sqrt(np.mean(np.square(true))))


def stride_table(h: dict, W: int, strides, starts=None) -> dict:
    """Errors against stride 1, averaged over every window start."""
    starts = range(h["n_snapshots"] - W) if starts is None else starts
    refs = {o: window_metrics(h, o, W, 1) for o in starts}
    table = {}
    for s in strides:
        rows = [window_metrics(h, o, W, s, refs[o]) for o in starts]
        keys = [k for k in rows[0] if not k.startswith("a_interp")]
        res = {k: float(np.mean([r[k] for r in rows])) for k in keys}
        res.update(
            {
                f"{k}_max": float(np.max([r[k] for r in rows]))
                for k in ("inc_fraction", "inc_changed", "inst_fraction", "cfg_changed")
            }
        )
        n = sum(r["a_interp_n"] for r in rows)
        res["a_interp_rms"] = float(np.sqrt(sum(r["a_interp_sq"] for r in rows) / n)) if n else 0.0
        res["a_change_rms"], res["a_change_true_rms"] = anisotropy_change(h, s, W // 2)
        res["snapshots_per_1e4_steps"] = 1e4 / (s * _steps_per_snapshot(h))
        table[s] = res
    return table


def _steps_per_snapshot(h: dict) -> int:
    return int(np.median(np.diff(h["step"])))


def check_window_rule(h: dict, o: int, W: int) -> None:
    """The window classifications at s = W are the library's increment classifications:
    ``classify(..., increments="rates")`` (the trapezoid) and, with orientations,
    ``increments="configuration"``."""
    mine = {"rates": window_classes(h["out"], [o, o + W])[0]}
    if "orientation" in h["ds"]:
        mine["configuration"] = window_configuration_classes(h, o, W, W)[0]
    for kind, codes in mine.items():
        with warnings.catch_warnings():  # a window of W steps: sparse on purpose
            warnings.simplefilter("ignore", SparseIncrementsWarning)
            lib = rs.classify(h["out"].isel(time=[o, o + W]), increments=kind).values[0]
        if not np.array_equal(codes, lib):
            raise AssertionError(f"window classes differ from classify(increments={kind!r}) in "
                                 f"{int((codes != lib).sum())} contacts")


# ----------------------------------------------------------------------------- output
def plot(dense: dict, sample: dict, meta: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(2, 2, figsize=(13, 9.5), constrained_layout=True)
    steps_d, steps_s = meta["dense_steps"], meta["sample_steps"]
    kb_d = meta["dense_bytes"] / 1e6

    def curve(ax, table, key, steps, label, **kw):
        s = np.array([k for k in table if k > 1])
        y = np.array([table[k][key] for k in s])
        ok = y > 0
        ax.plot(s[ok] * steps, y[ok], marker=kw.pop("marker", "o"), label=label, **kw)

    def dress(
        ax, table, steps, title, ylabel, mb=kb_d, fields="kinematics", legend="best", ylim=None
    ):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        xs = np.array(list(table)) * steps
        ax.set_xticks(xs)
        ax.set_xticklabels([str(x) for x in xs])
        ax.set_xlim(xs[0] / 1.3, xs[-1] * 1.3)
        ax.set_xlabel("steps between stored snapshots (stride; stride 1 = the reference, error 0)")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10.5, loc="left")
        ax.grid(True, which="major", alpha=0.3)
        ax.grid(True, which="minor", axis="y", alpha=0.1)
        top = ax.secondary_xaxis(
            "top",
            functions=(lambda x: 1e4 / np.maximum(x, 1e-9), lambda n: 1e4 / np.maximum(n, 1e-9)),
        )
        top.set_xticks(1e4 / xs)
        top.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        top.set_xticklabels([f"{1e4 / x:.4g}\n{1e4 / x * mb:.3g} MB" for x in xs], fontsize=8)
        top.set_xlabel(
            f"storage: snapshots kept per $10^4$ steps, and their size (fields='{fields}')",
            fontsize=9,
        )
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.legend(fontsize=8.5, loc=legend, framealpha=0.9)

    def rolling_curves(ax, data, steps):
        """The rolling/sliding errors of increments and rates (panels a and d)."""
        curve(ax, data, "inc_changed", steps, "increments: share of contacts whose class changes", color="C3")
        curve(ax, data, "inc_fraction", steps, "increments: |rolling fraction error|", color="C1")
        curve(ax, data, "inst_fraction", steps, "rates: |window-mean rolling fraction error|", color="C0")
        curve(ax, data, "inst_share_rms", steps, "rates: RMS error of each contact's rolling share", color="C9",
              ls="--")

    ax = axes[0, 0]
    rolling_curves(ax, dense, steps_d)
    curve(
        ax,
        dense,
        "naive_fraction",
        steps_d,
        "naive: mean of fractions(sub, increments=\"rates\")",
        color="0.5",
        ls=":",
        marker="s",
    )
    ax.axhline(1 / meta["dense_contacts"], color="k", lw=0.8, ls="--")
    ax.text(steps_d * 1.9, 1 / meta["dense_contacts"] * 1.12, "one contact", fontsize=8)
    whole = meta["whole"]
    shown = [s for s in whole if s > 1 and whole[s]["inc_changed"] > 0]
    ax.plot([s * steps_d for s in shown], [whole[s]["inc_changed"] for s in shown],
            color="C3", ls="none", marker="D", mfc="none",
            label=f"increments, whole history ({meta['whole_W']} steps) as one window")
    worst = max(max(r["cfg_changed_max"] for r in dense.values()), max(r["cfg_changed"] for r in whole.values()))
    ax.text(steps_d * 0.85, 0.9, "configuration increments (positions + orientations): "
            + ("no persisting contact changes class\n at any stride, up to the whole history"
               if worst == 0 else f"at most {worst:.2g} of the persisting contacts change class")
            + f" ({meta['whole_W']} steps)", fontsize=8, color="C2", va="top")
    dress(
        ax,
        dense,
        steps_d,
        legend="lower right",
        ylim=(2e-5, 2.0),
        title=f"(a) rolling/sliding, dense history: window of {meta['dense_W']} steps "
        f"(shear strain {meta['dense_strain']:.1e}),\n    mean over {meta['dense_windows']} window starts",
        ylabel="error against stride 1",
    )
    ax.set_xlim(right=max(whole) * steps_d * 1.3)  # room for the whole-history window
    ticks = sorted(set(dense) | set(whole))
    ax.set_xticks([s * steps_d for s in ticks], [str(s * steps_d) for s in ticks])

    ax = axes[0, 1]
    curve(
        ax,
        dense,
        "inc_sliding_err",
        steps_d,
        "sliding increment vector: median relative error",
        color="C2",
    )
    curve(
        ax,
        dense,
        "inc_rolling_err",
        steps_d,
        "rolling_3 increment vector: median relative error",
        color="C4",
    )
    curve(ax, dense, "cfg_sliding_err", steps_d, "configuration increments: sliding, median relative error",
          color="C2", ls="--", marker="v")
    curve(ax, dense, "cfg_rolling_err", steps_d, "configuration increments: rolling_3, median relative error",
          color="C4", ls="--", marker="v")
    ax2 = ax.twinx()
    lags = np.array(list(meta["corr"]["sliding"]))
    for motion, color in (("sliding", "C2"), ("rolling_3", "C4")):
        ax2.plot(lags * steps_d, [meta["corr"][motion][k] for k in lags], color=color, ls=":", marker="x",
                 label=motion)
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("dotted: correlation of the rate vectors at lag = stride", fontsize=9)
    dress(
        ax,
        dense,
        steps_d,
        legend="center right",
        title="(b) why: trapezoid error of the increments over the window (solid),\n"
        "    rates decorrelate within ~8 steps and partly recover at 16 (contact vibration);\n"
        "    configuration increments (dashed) do not see the vibration",
        ylabel="median relative error of the window increment",
    )

    ax = axes[1, 0]
    curve(
        ax,
        dense,
        "a_interp_rms",
        steps_d,
        "a at unstored instants, interpolated: RMS error",
        color="C0",
    )
    curve(
        ax,
        dense,
        "a_change_rms",
        steps_d,
        f"change of a over {meta['dense_W'] // 2} steps from any instant: RMS error",
        color="C3",
    )
    curve(ax, dense, "a_mean", steps_d, "window-mean of a: |error|", color="C1")
    ax.axhline(dense[1]["a_change_true_rms"], color="C3", lw=0.8, ls="--")
    ax.text(
        steps_d * 1.9,
        dense[1]["a_change_true_rms"] * 1.1,
        f"RMS true change over {meta['dense_W'] // 2} steps",
        fontsize=8,
        color="C3",
    )
    ax.axhline(meta["a_jump"], color="k", lw=0.8, ls="--")
    ax.text(
        steps_d * 1.9,
        meta["a_jump"] * 0.86,
        "median |jump of a| when one contact opens/closes",
        fontsize=8,
        va="top",
    )
    dress(
        ax,
        dense,
        steps_d,
        ylim=(1e-4, 3e-2),
        legend="lower right",
        title=f"(c) contact-normal anisotropy a = {meta['a_mean']:.3f}, dense history "
        "(exact at stored snapshots;\n    change between stored snapshots exact)",
        ylabel="error of a (dimensionless)",
    )

    ax = axes[1, 1]
    rolling_curves(ax, sample, steps_s)
    curve(
        ax,
        sample,
        "a_interp_rms",
        steps_s,
        "anisotropy a interpolated: RMS error",
        color="k",
        marker="^",
    )
    curve(
        ax, sample, "a_mean", steps_s, "window-mean of a: |error|", color="0.5", marker="^", ls="--"
    )
    dress(
        ax,
        sample,
        steps_s,
        mb=meta["sample_bytes"] / 1e6,
        fields="full",
        legend="upper left",
        ylim=(1e-3, 10.0),
        title=f"(d) embedded sample: window of {meta['sample_W']} snapshots = "
        f"{meta['sample_W'] * steps_s} steps (strain {meta['sample_strain']:.3f}),\n"
        f"    mean over {meta['sample_windows']} starts; reference = every {steps_s} steps (not converged)",
        ylabel=f"error against stride 1 (= {steps_s} steps)",
    )
    if all(np.isfinite(r["cfg_changed"]) for r in sample.values()):  # the sample has orientations
        worst = max(r["cfg_changed_max"] for r in sample.values())
        ax.text(steps_s * 1.1, 1.3e-3, "configuration increments (positions + orientations):\n "
                + ("no persisting contact changes class at any stride" if worst == 0
                   else f"at most {worst:.2g} of the persisting contacts change class"),
                fontsize=8, color="C2", va="bottom")
    fig.suptitle(
        "How often to write snapshots: error of rolling/sliding fractions and fabric anisotropy "
        "against the snapshot stride (YADE periodic simple shear, 150 spheres)",
        fontsize=12,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


COLUMNS = [
    ("cfg_changed", "config: class changed"),
    ("cfg_changed_max", "(max)"),
    ("cfg_persisting", "config: persisting contacts"),
    ("cfg_sliding_err", "config: sliding inc. rel. err"),
    ("cfg_rolling_err", "config: rolling_3 inc. rel. err"),
    ("cfg_vs_rates_changed", "config vs rates at stride 1: class differs"),
    ("inc_changed", "inc: class changed"),
    ("inc_changed_max", "(max)"),
    ("inc_fraction", "inc: f_roll err"),
    ("inc_fraction_max", "(max)"),
    ("inst_fraction", "rates: window-mean f_roll err"),
    ("inst_share_rms", "rates: per-contact share RMS"),
    ("naive_fraction", "naive f_roll err"),
    ("inc_sliding_err", "sliding inc. rel. err"),
    ("inc_rolling_err", "rolling_3 inc. rel. err"),
    ("a_interp_rms", "a interp. RMS"),
    ("a_mean", "a window-mean err"),
    ("a_change_rms", "a change RMS err"),
]


def markdown(dense: dict, sample: dict, meta: dict) -> str:
    def table(tab, steps, name):
        head = (
            "| stride [steps] | snapshots / 1e4 steps | " + " | ".join(c for _, c in COLUMNS) + " |"
        )
        lines = [f"**{name}**", "", head, "|" + "---|" * (len(COLUMNS) + 2)]
        for s, r in tab.items():
            lines.append(
                f"| {s * steps} | {r['snapshots_per_1e4_steps']:.4g} | "
                + " | ".join(f"{r[k]:.0f}" if k == "cfg_persisting" else f"{r[k]:.2g}" for k, _ in COLUMNS)
                + " |"
            )
        return lines

    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    intro = (
        "Errors against stride 1 of the same history, means over every window start "
        "(definitions: the docstring of `benchmarks/stride.py`). `config`: classification of "
        "the configuration increments (`fabric.analyses.configuration_increments`, from "
        "positions and orientations) summed over the kept intervals of the window, against "
        "the same at stride 1, over the contacts that persist through the window (classified "
        "at both strides); `inc`: classification of the trapezoid increments of the rates over "
        "the window; `rates`: instantaneous classification, averaged over the window. The "
        "embedded sample has orientations too (recorder v3): its `config` columns compare against "
        "its own stride (508 steps), not a converged reference."
    )
    out = [f"<!-- python benchmarks/stride.py, {now} -->", "", intro, ""]
    out += table(
        dense,
        meta["dense_steps"],
        f"Dense history (tests/data/yade/dense, every step, {meta['dense_contacts']} contacts): "
        f"window {meta['dense_W']} steps = shear strain {meta['dense_strain']:.2e}, "
        f"{meta['dense_windows']} starts; RMS true change of a over {meta['dense_W'] // 2} steps "
        f"{dense[1]['a_change_true_rms']:.2g}; a = {meta['a_mean']:.3f}; median |jump of a| per contact event "
        f"{meta['a_jump']:.2g}; snapshot file {meta['dense_bytes'] / 1e3:.1f} kB (fields='kinematics')",
    )
    out += [""]
    out += table(
        meta["whole"],
        meta["dense_steps"],
        f"Dense history, the whole of it as one window ({meta['whole_W']} steps, shear strain "
        f"{meta['whole_strain']:.2e})",
    )
    out += [""]
    out += table(
        sample,
        meta["sample_steps"],
        f"Embedded sample (fabric/data/yade-shear, every {meta['sample_steps']} steps): window "
        f"{meta['sample_W']} snapshots = {meta['sample_W'] * meta['sample_steps']} steps = strain "
        f"{meta['sample_strain']:.3f}, {meta['sample_windows']} starts; snapshot file "
        f"{meta['sample_bytes'] / 1e3:.1f} kB (fields='full')",
    )
    corr = meta["corr"]
    out += [
        "",
        "Correlation of the rate vectors at a lag (dense history, contacts active throughout):",
        "",
        "| lag [steps] | " + " | ".join(str(k) for k in corr["sliding"]) + " |",
        "|---|" + "---|" * len(corr["sliding"]),
        "| sliding | " + " | ".join(f"{v:.3f}" for v in corr["sliding"].values()) + " |",
        "| rolling_3 | " + " | ".join(f"{v:.3f}" for v in corr["rolling_3"].values()) + " |",
        "",
    ]
    return "\n".join(out) + "\n"


def run(dense_W: int = 32, sample_W: int = 8) -> tuple[dict, dict, dict]:
    d = load(str(DENSE / "dense_*.npz"))
    smp = load(str(fabric.data.sample_path() / "*.npz"))
    check_window_rule(d, 0, dense_W)
    check_window_rule(smp, 0, sample_W)
    for h in (d, smp):  # subsampling does not change an instantaneous class
        idx = list(range(0, h["n_snapshots"], 4))
        if not np.array_equal(rs.classify(h["out"].isel(time=idx)).values, h["classes"][idx]):
            raise AssertionError("instantaneous classes depend on the subsampling")
    dense = stride_table(d, dense_W, DENSE_STRIDES)
    whole_W = d["n_snapshots"] - 1
    whole = stride_table(d, whole_W, [s for s in WHOLE_STRIDES if whole_W % s == 0], starts=[0])
    sample = stride_table(smp, sample_W, SAMPLE_STRIDES)
    jumps = np.abs(np.diff(d["a"]))[np.diff(d["n_contacts"]) != 0]
    rate = float(
        d["ds"]["cell_rate"].isel(time=0).sel(i="x", j="y")
        / d["ds"]["cell"].isel(time=0).sel(i="y", j="y")
    )
    meta = {
        "dense_steps": _steps_per_snapshot(d),
        "sample_steps": _steps_per_snapshot(smp),
        "dense_W": dense_W,
        "whole": whole,
        "whole_W": whole_W,
        "whole_strain": rate * (d["t"][whole_W] - d["t"][0]),
        "sample_W": sample_W,
        "dense_windows": d["n_snapshots"] - dense_W,
        "sample_windows": smp["n_snapshots"] - sample_W,
        "dense_strain": rate * (d["t"][dense_W] - d["t"][0]),
        "sample_strain": rate * (smp["t"][sample_W] - smp["t"][0]),
        "dense_bytes": d["bytes_per_snapshot"],
        "sample_bytes": smp["bytes_per_snapshot"],
        "dense_contacts": int(np.median(d["n_contacts"])),
        "a_mean": float(np.mean(d["a"])),
        "a_jump": float(np.median(jumps)) if len(jumps) else np.nan,
        "corr": rate_correlation(d, DENSE_STRIDES[1:]),
    }
    return dense, sample, meta


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--png", default=str(ROOT / "docs" / "stride_accuracy.png"))
    p.add_argument("--md", default=str(HERE / "results" / "stride_accuracy.md"))
    args = p.parse_args(argv)
    dense, sample, meta = run()
    text = markdown(dense, sample, meta)
    Path(args.md).parent.mkdir(parents=True, exist_ok=True)
    Path(args.md).write_text(text)
    plot(dense, sample, meta, Path(args.png))
    print(text)
    print(f"wrote {args.md} and {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
