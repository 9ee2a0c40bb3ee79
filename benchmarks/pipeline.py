"""The out-of-core pipeline over long histories: throughput and peak memory against size.

Run: ``python benchmarks/pipeline.py [--sizes 0.5 1 2 5] [--contacts 100000] [--dir /tmp]``.

A physically consistent long history is made from the embedded YADE sample
(``fabric.data.load_sample()``: 150 spheres under simple shear, 426 contact columns, 20
snapshots): each snapshot of the long history replays a sample snapshot (0, 1, ..., 19,
18, ..., 1, 0, ...: the shear goes back and forth, so every interval is a real one), and
its contacts are the sample's contacts tiled to ``--contacts`` columns. Copy ``k`` is the
sample assembly rigidly rotated by a small random rotation (up to 5 degrees) and scaled
by ``1 +- 1 %`` (lengths, and velocities with them), with particle ids offset by ``150 k``;
the rates get a ``1e-3`` relative noise per contact-snapshot so that no two copies are
bit-identical. Normals stay unit vectors, arms stay along the normal, activity follows
the sample: the values stay those of a real sheared packing.

Archives of about ``--sizes`` GB (zlib 4 + shuffle, the default) are written with
``fabric.io.to_archive`` from a generator of 16-snapshot blocks (the generation itself
is bounded too). Over each, in a fresh process (so that ``ru_maxrss`` is this run's):

1. ``fabric.pipeline.decompose_archive``: all nine motions, into a new archive;
2. ``fabric.pipeline.summarize`` on that archive: rolling_3 versus sliding fractions,
   the contact-normal fabric tensor and the mean magnitude of every motion, over time;

first on the threaded scheduler (2 threads), then on a ``LocalCluster`` of 2 worker
processes (1 thread each; peak memory of the client and of each worker), whose results
must be identical. Prints a table and writes ``benchmarks/results/pipeline.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr

HERE = Path(__file__).resolve().parent
BLOCK = 16
VECTORS = ("normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q",
           "force_normal", "force_tangential")
SCALARS = ("radius_p", "radius_q", "overlap")
LENGTHS = {"arm_p", "arm_q", "radius_p", "radius_q", "overlap", "velocity_p", "velocity_q"}
RATES = {"velocity_p", "velocity_q", "spin_p", "spin_q"}


def _rotations(n: int, max_angle: float, rng) -> np.ndarray:
    """``n`` rotation matrices about random axes by angles up to ``max_angle`` (rad)."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, max_angle, n)
    k = np.zeros((n, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


class LongHistory:
    """Blocks of a long history made by replaying and tiling the embedded YADE sample."""

    def __init__(self, n_contacts: int = 100_000, seed: int = 0):
        import fabric.data

        sample = fabric.data.load_sample()
        self.sample = sample
        self.n_sample_t = sample.sizes["time"]
        n0 = sample.sizes["contact"]
        self.copies = -(-n_contacts // n0)
        self.n_contacts = n_contacts
        rng = np.random.default_rng(seed)
        self.rot = _rotations(self.copies, np.radians(5.0), rng)
        self.scale = 1.0 + 0.01 * rng.uniform(-1, 1, self.copies)
        self.rng = rng
        n_particles = sample.sizes["particle"]
        offset = (n_particles * np.arange(self.copies))[:, None]
        self.p = (sample["p"].values[None, :] + offset).reshape(-1)[:n_contacts]
        self.q = (sample["q"].values[None, :] + offset).reshape(-1)[:n_contacts]
        self.values = {n: sample[n].values for n in VECTORS + SCALARS}
        self.active = sample["active"].values
        t = sample["time"].values
        self.dt = float(np.mean(np.diff(t)))
        self.t0 = float(t[0])
        self.dstep = int(np.round(np.mean(np.diff(sample["step"].values))))

    def replayed(self, k: np.ndarray) -> np.ndarray:
        """Sample snapshot replayed at long-history snapshot ``k`` (back and forth)."""
        period = 2 * (self.n_sample_t - 1)
        m = k % period
        return np.where(m < self.n_sample_t, m, period - m)

    def block(self, start: int, stop: int) -> xr.Dataset:
        """Snapshots ``start .. stop - 1`` as a dataset in the data contract."""
        from fabric.schema import VARIABLES

        k = np.arange(start, stop)
        idx = self.replayed(k)
        nt, n = len(k), self.n_contacts
        data = {}
        for name in VECTORS:
            v = self.values[name][idx]  # (t, c0, 3)
            out = np.einsum("kab,tcb->tkca", self.rot, v)  # rigidly rotated copies
            if name in LENGTHS:
                out *= self.scale[None, :, None, None]
            out = out.reshape(nt, -1, 3)[:, :n]
            if name in RATES:
                out *= 1.0 + 1e-3 * self.rng.standard_normal(out.shape)
            data[name] = out
        for name in SCALARS:
            v = self.values[name][idx][:, None, :] * self.scale[None, :, None]
            data[name] = v.reshape(nt, -1)[:, :n]
        active = np.broadcast_to(self.active[idx][:, None, :], (nt, self.copies, self.active.shape[1]))
        active = active.reshape(nt, -1)[:, :n]
        ds = xr.Dataset(coords={
            "time": ("time", self.t0 + self.dt * k, {"units": "s", "long_name": "time"}),
            "step": ("time", self.sample["step"].values[0] + self.dstep * k),
            "i": ["x", "y", "z"],
            "p": ("contact", self.p), "q": ("contact", self.q),
        })
        for name, values in data.items():
            ds[name] = (VARIABLES[name].dims if name in VARIABLES else ("time", "contact", "i"), values,
                        VARIABLES[name].attrs() if name in VARIABLES else {})
        ds["active"] = (("time", "contact"), np.ascontiguousarray(active), VARIABLES["active"].attrs())
        ds.attrs = {"source": "YADE 2023.02a sample, replayed and tiled by benchmarks/pipeline.py",
                    "engine": "YADE", "engine_version": "2023.02a"}
        return ds

    def blocks(self, n_snapshots: int):
        for start in range(0, n_snapshots, BLOCK):
            yield self.block(start, min(n_snapshots, start + BLOCK))


def write_archive(path: Path, n_snapshots: int, n_contacts: int) -> float:
    from fabric.io import to_archive

    start = time.perf_counter()
    to_archive(LongHistory(n_contacts).blocks(n_snapshots), path)
    return time.perf_counter() - start


def bytes_per_snapshot(directory: Path, n_contacts: int) -> float:
    """Compressed size per snapshot, from a probe of 32 snapshots."""
    probe = directory / "probe.nc"
    write_archive(probe, 2 * BLOCK, n_contacts)
    size = probe.stat().st_size / (2 * BLOCK)
    probe.unlink()
    return size


# ---------------------------------------------------------------------------------------
# One run, in its own process
# ---------------------------------------------------------------------------------------


def _maxrss() -> int:
    """Peak resident bytes of this process. ``VmHWM`` (Linux): the high-water mark of this
    process's own memory; ``ru_maxrss`` would also carry the parent's resident size at
    fork, which Linux keeps across exec."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux


def run_one(archive: str, work: str, scheduler: str, budget: str) -> dict:
    """Decompose (all motions) then summarize; timings and peak memory (this process)."""
    import fabric
    from fabric import pipeline

    base = _maxrss()
    decomposed, summary = Path(work) / "decomposed.nc", Path(work) / "summary.nc"
    client = cluster = None
    if scheduler == "cluster":
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=":0",
                               memory_limit="4GiB")
        client = Client(cluster)
        target = cluster.scheduler_address
    else:
        target = "threads"
    t0 = time.perf_counter()
    pipeline.decompose_archive(archive, decomposed, memory_budget=budget, scheduler=target, progress=False)
    t1 = time.perf_counter()
    pipeline.summarize(decomposed, summary, motions=list(fabric.ALL_MOTIONS), memory_budget=budget,
                       scheduler=target, progress=False)
    t2 = time.perf_counter()
    out = {"decompose_s": t1 - t0, "summarize_s": t2 - t1, "client_rss": _maxrss(), "base_rss": base,
           "decomposed_bytes": decomposed.stat().st_size}
    if client is not None:
        rss = client.run(_maxrss)
        out["worker_rss"] = sorted(rss.values())
        client.close()
        cluster.close()
    return out


def _subprocess(archive: Path, work: Path, scheduler: str, budget: str) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    code = (f"import json, sys; sys.path.insert(0, {str(HERE)!r}); import pipeline as b; "
            f"print('RESULT', json.dumps(b.run_one({str(archive)!r}, {str(work)!r}, {scheduler!r}, {budget!r})))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(f"run failed:\n{proc.stderr[-4000:]}")
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def _same(a: Path, b: Path) -> bool:
    """The two summaries are identical (every value, NaN where NaN)."""
    import fabric

    x, y = fabric.open_archive(a).load(), fabric.open_archive(b).load()
    return all(np.array_equal(x[v].values, y[v].values, equal_nan=True) for v in x.data_vars)


def _same_block(a: Path, b: Path) -> bool:
    """The first and last time chunks of the two decomposed archives are identical."""
    import fabric

    x, y = fabric.open_archive(a), fabric.open_archive(b)
    n = x.sizes["time"]
    ok = True
    for sl in (slice(0, BLOCK), slice(max(0, n - BLOCK), n)):
        xs, ys = x.isel(time=sl).load(), y.isel(time=sl).load()
        ok &= all(np.array_equal(xs[v].values, ys[v].values, equal_nan=True) for v in xs.data_vars)
    x.close(), y.close()
    return bool(ok)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.5, 1, 2, 5], help="archive sizes, GB")
    parser.add_argument("--contacts", type=int, default=100_000)
    parser.add_argument("--budget", default="256MiB", help="memory budget per task")
    parser.add_argument("--dir", default="/tmp", help="scratch folder (needs ~3x the largest size)")
    parser.add_argument("--no-cluster", action="store_true", help="skip the LocalCluster runs")
    args = parser.parse_args()

    scratch = Path(args.dir) / f"fabric-pipeline-bench-{os.getpid()}"
    scratch.mkdir(parents=True)
    free = shutil.disk_usage(scratch).free
    need = 3.2e9 * max(args.sizes)
    if free < need:
        raise SystemExit(f"{scratch}: {free / 1e9:.1f} GB free, the {max(args.sizes)} GB run needs {need / 1e9:.0f}")
    rows = []
    try:
        per_snapshot = bytes_per_snapshot(scratch, args.contacts)
        print(f"{args.contacts} contacts per snapshot: {per_snapshot / 1e6:.1f} MB per snapshot compressed",
              flush=True)
        for size in args.sizes:
            n_t = max(BLOCK, int(round(size * 1e9 / per_snapshot / BLOCK)) * BLOCK)
            archive = scratch / f"history-{size:g}GB.nc"
            gen = write_archive(archive, n_t, args.contacts)
            row = {"size_gb": archive.stat().st_size / 1e9, "snapshots": n_t, "contacts": args.contacts,
                   "generate_s": gen}
            print(f"{archive.name}: {row['size_gb']:.2f} GB, {n_t} snapshots (written in {gen:.0f} s)", flush=True)
            row["threads"] = _subprocess(archive, scratch / "threads", "threads", args.budget)
            print(f"  threads: {json.dumps(row['threads'])}", flush=True)
            if not args.no_cluster:
                row["cluster"] = _subprocess(archive, scratch / "cluster", "cluster", args.budget)
                row["identical"] = (_same(scratch / "threads" / "summary.nc", scratch / "cluster" / "summary.nc")
                                    and _same_block(scratch / "threads" / "decomposed.nc",
                                                    scratch / "cluster" / "decomposed.nc"))
                print(f"  cluster: {json.dumps(row['cluster'])}; identical: {row['identical']}", flush=True)
            rows.append(row)
            archive.unlink()
            for sub in ("threads", "cluster"):
                shutil.rmtree(scratch / sub, ignore_errors=True)
            _report(rows, args)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _report(rows: list[dict], args) -> None:
    mb = 1 / 2**20
    head = ("| archive | snapshots x contacts | scheduler | decompose s | summarize s | contact-snapshots/s "
            "| peak RSS (MiB) | identical |")
    lines = [
        "# Out-of-core pipeline: throughput and peak memory against archive size",
        "",
        f"`python benchmarks/pipeline.py --sizes {' '.join(f'{s:g}' for s in args.sizes)} "
        f"--contacts {args.contacts} --budget {args.budget}`; {platform.node()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}.",
        "",
        "History: the embedded YADE simple-shear sample replayed (back and forth over its 20 snapshots) and "
        f"tiled to {args.contacts} contacts per snapshot (rotated, scaled copies; ~83 % active). Pipeline: "
        "`decompose_archive` (all nine motions, to a new archive, zlib 4) then `summarize` on it (rolling_3 "
        "vs sliding fractions, contact-normal fabric tensor, mean |motion| of all nine, over time). "
        "Throughput: snapshots x contact columns over the total wall time of both steps. Peak RSS: "
        "`VmHWM` of a fresh process (the client; on the cluster also each worker, 1 thread each).",
        "",
        head,
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = r["snapshots"] * r["contacts"]
        for kind in ("threads", "cluster"):
            if kind not in r:
                continue
            m = r[kind]
            total = m["decompose_s"] + m["summarize_s"]
            rss = f"{m['client_rss'] * mb:.0f}"
            if kind == "cluster":
                rss = f"client {rss}, workers {', '.join(f'{w * mb:.0f}' for w in m['worker_rss'])}"
            ident = "" if kind == "threads" else ("yes" if r.get("identical") else "NO")
            label = "threads (2)" if kind == "threads" else "LocalCluster 2x1"
            lines.append(f"| {r['size_gb']:.2f} GB | {r['snapshots']} x {r['contacts']} | {label} | "
                         f"{m['decompose_s']:.1f} | {m['summarize_s']:.1f} | {cells / total:.3g} | {rss} | {ident} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = HERE / "results" / "pipeline.md"
    out.parent.mkdir(exist_ok=True)
    out.write_text(text)


if __name__ == "__main__":
    main()
