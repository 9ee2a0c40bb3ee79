"""Speed against accuracy: every way the toolkit computes the motions, side by side.

Run: ``python benchmarks/speed_accuracy.py`` (about two minutes). For each motion family
and each method, throughput (contacts per second, measured in this one run) and the
maximum and median relative error against a 40-digit mpmath reference written from the
paper's definitions (benchmarks/_reference.py) on a sample of contacts. Writes
``docs/speed_accuracy.png`` and ``benchmarks/results/speed_accuracy.md``.

Methods: the fused numba kernels (``backend="numba"``) and the numpy reference kernels
(``backend="numpy"``), each in float64 and float32; the matrix form (the [A(.)] blocks of
``fabric.kinematics.matrices`` applied with einsum, float64); for the rigid motion also a
per-contact numerical pseudo-inverse of [T] (``numpy.linalg.pinv``, SVD).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import fabric
from fabric.kinematics import matrices
from fabric.synthetic import random_contacts

sys.path.insert(0, str(Path(__file__).parent))
import _reference  # noqa: E402
from _bandwidth import best_time  # noqa: E402

FAMILIES = {
    "rigid": ("rigid_velocity", "rigid_spin"),
    "deformation": ("deformation", "normal_deformation", "sliding"),
    "rolling_1 + twisting": ("rolling_1", "twisting"),
    "rolling_2": ("rolling_2",),
    "rolling_3": ("rolling_3",),
}
INPUTS = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")


def matrix_blocks(v, family):
    n = v["normal"]
    if family == "rigid":
        return [matrices.rigid_matrix(v["arm_p"], v["arm_q"])]
    if family == "deformation":
        return [matrices.deformation_matrix(v["arm_p"], v["arm_q"])]
    if family == "rolling_1 + twisting":
        return [matrices.rolling_1_matrix(n), matrices.twisting_matrix(n)]
    if family == "rolling_2":
        return [matrices.rolling_2_matrix(v["arm_p"], v["arm_q"])]
    kp, kq = matrices.sphere_curvature(n, v["radius_p"]), matrices.sphere_curvature(n, v["radius_q"])
    return [matrices.rolling_3_matrix(v["arm_p"], v["arm_q"], n, kp, kq)]


def by_matrix(ds, family):
    v = {k: ds[k].values for k in INPUTS}
    m = matrices.motion_vector(v["velocity_p"], v["spin_p"], v["velocity_q"], v["spin_q"])
    parts = [np.einsum("...ij,...j->...i", a, m) for a in matrix_blocks(v, family)]
    if family == "deformation":  # normal part and sliding from the deformation rows
        d = parts[0]
        dn = np.einsum("...i,...i->...", d, v["normal"])
        return [d, dn, d - dn[..., None] * v["normal"]]
    if family == "rigid":
        return [parts[0][..., :3], parts[0][..., 3:]]
    if family == "rolling_1 + twisting":
        return [parts[0], parts[1][..., 0]]
    return parts


def by_pinv(ds, family):
    v = {k: ds[k].values for k in INPUTS}
    m = matrices.motion_vector(v["velocity_p"], v["spin_p"], v["velocity_q"], v["spin_q"])
    x = np.einsum("...ij,...j->...i", np.linalg.pinv(matrices.observer_matrix(v["arm_p"], v["arm_q"])), m)
    return [x[..., :3], x[..., 3:]]


_CAST = {}


def cast(ds, dtype):
    """The dataset in ``dtype``, converted once (not inside the timed call)."""
    key = (id(ds), np.dtype(dtype))
    if key not in _CAST:
        _CAST[key] = ds[list(INPUTS)].astype(dtype)
    return _CAST[key]


def by_decompose(engine, dtype):
    def run(ds, family):
        data = cast(ds, dtype) if dtype != np.float64 else ds
        out = fabric.decompose(data, list(FAMILIES[family]), backend=engine)
        return [out[name].values for name in FAMILIES[family]]

    return run


METHODS = {
    "numba float64": by_decompose("numba", np.float64),
    "numba float32": by_decompose("numba", np.float32),
    "numpy float64": by_decompose("numpy", np.float64),
    "numpy float32": by_decompose("numpy", np.float32),
    "matrix form (einsum)": by_matrix,
    "pinv(T) per contact": by_pinv,
}


def errors(method, sample, reference, family):
    got = method(sample, family)
    rel = []
    for c, ref in enumerate(reference):
        values = np.concatenate([np.atleast_1d(np.asarray(g)[0, c]).astype(np.float64) for g in got])
        truth = np.concatenate([ref[name] for name in FAMILIES[family]])
        rel.append(np.linalg.norm(values - truth) / np.linalg.norm(truth))
    return np.max(rel), np.median(rel)


def main():
    sample = random_contacts(1, 300, seed=11)
    reference = []
    for c in range(sample.sizes["contact"]):
        one = {k: sample[k].values[0, c] for k in INPUTS}
        reference.append(_reference.contact(one))
    big = random_contacts(4, 250_000, seed=12)
    small = big.isel(time=slice(0, 1), contact=slice(0, 50_000))
    rows = []
    for name, method in METHODS.items():
        for family in FAMILIES:
            if name.startswith("pinv") and family != "rigid":
                continue
            data = small if name.startswith(("matrix", "pinv", "numpy")) else big
            size = data.sizes["time"] * data.sizes["contact"]
            method(data, family)  # compile, cast and page in outside the timing
            rate = size / best_time(lambda: method(data, family), repeats=2)
            worst, median = errors(method, sample, reference, family)
            rows.append((family, name, rate, worst, median))
            print(f"{family:22s} {name:22s} {rate / 1e6:10.2f} M/s  max {worst:9.2e}  median {median:9.2e}", flush=True)
    write_table(rows)
    chart(rows)


def write_table(rows):
    lines = [
        "| motion family | method | M contacts/s | max rel. error | median rel. error |",
        "|---|---|---|---|---|",
    ]
    for family, name, rate, worst, median in rows:
        lines.append(f"| {family} | {name} | {rate / 1e6:.2f} | {worst:.1e} | {median:.1e} |")
    text = "\n".join(lines) + "\n"
    out = Path(__file__).parent / "results" / "speed_accuracy.md"
    out.parent.mkdir(exist_ok=True)
    out.write_text(f"<!-- python benchmarks/speed_accuracy.py, {time.strftime('%Y-%m-%d %H:%M')} -->\n" + text)
    print(text)


def chart(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = list(FAMILIES)
    methods = list(METHODS)
    markers = dict(zip(methods, "os^vDX"))
    colours = dict(zip(families, plt.get_cmap("tab10").colors))
    fig, ax = plt.subplots(figsize=(8, 5.5), constrained_layout=True)
    for family, name, rate, worst, median in rows:
        ax.scatter(rate, max(worst, 1e-17), marker=markers[name], color=colours[family], s=60,
                   edgecolor="k", linewidth=0.5, zorder=3)
        ax.plot([rate, rate], [max(median, 1e-17), max(worst, 1e-17)], color=colours[family], lw=1, alpha=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("throughput [contacts per second, 2 cores]")
    ax.set_ylabel("relative error against 40-digit reference\n(marker: maximum; line down to the median)")
    ax.axhline(np.finfo(np.float64).eps, color="0.6", ls=":", lw=1)
    ax.axhline(np.finfo(np.float32).eps, color="0.6", ls=":", lw=1)
    ax.text(ax.get_xlim()[0] if False else 1.1e5, np.finfo(np.float64).eps * 1.3, "float64 eps", color="0.4", fontsize=8)
    ax.text(1.1e5, np.finfo(np.float32).eps * 1.3, "float32 eps", color="0.4", fontsize=8)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker=markers[m], ls="", color="0.3", label=m) for m in methods]
    handles += [Line2D([], [], marker="s", ls="", color=colours[f], label=f) for f in families]
    ax.legend(handles=handles, fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title("Kuhn & Bagi (2005) motions: speed against accuracy")
    ax.grid(True, which="major", alpha=0.3)
    out = Path(__file__).parent.parent / "docs" / "speed_accuracy.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
