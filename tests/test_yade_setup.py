"""`fabric yade-recorder`: the printed lines load this installation's recorder, and a real
YADE run with them (where YADE is installed) records snapshots that read_yade takes."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

import fabric
from fabric.io import yade_recorder, yade_setup

from fabric.cli import main


def test_path_is_the_installed_recorder(capsys):
    assert main(["yade-recorder", "--path"]) == 0
    assert capsys.readouterr().out.strip() == str(yade_setup.recorder_path())
    assert yade_setup.recorder_path().samefile(yade_recorder.__file__)


def test_snippet_loads_the_recorder_without_fabric(tmp_path, capsys):
    assert main(["yade-recorder", "--outdir", str(tmp_path / "rec"), "--every", "25"]) == 0
    out = capsys.readouterr().out
    assert "iterPeriod=25" in out and "rec()" in out
    # YADE's interpreter has no fabric: run the lines where fabric cannot be imported
    probe = out + ("\nimport sys\nassert 'fabric' not in sys.modules\n"
                   "print(type(rec).__name__, rec.outdir, rec.fields)\n")
    done = subprocess.run([sys.executable, "-I", "-c", probe], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["Recorder", str(tmp_path / "rec"), "full"]
    assert (tmp_path / "rec").is_dir()


@pytest.mark.parametrize("argv, message", [
    (["--every", "0"], "--every must be at least 1 step, not 0"),
    (["--fields", "all"], "invalid choice: 'all'"),
])
def test_bad_options_are_named(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["yade-recorder", *argv])
    assert stop.value.code != 0
    assert message in str(stop.value.code) + capsys.readouterr().err


SCENE = """
from yade import pack, utils
O.periodic = True
O.cell.hSize = Matrix3(0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.01)
sp = pack.SpherePack(); sp.makeCloud((0, 0, 0), (0.01, 0.01, 0.01), rMean=1.6e-3, periodic=True, seed=1)
sp.toSimulation()
O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb()]),
             InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_FrictPhys()],
                             [Law2_ScGeom_FrictPhys_CundallStrack()]),
             PyRunner(command="rec()", iterPeriod=10), NewtonIntegrator(damping=0.2)]
O.dt = 0.5 * utils.PWaveTimeStep()
O.cell.velGrad = Matrix3(-2, 0, 0, 0, -2, 0, 0, 0, -2)
O.run(41, True)
"""


@pytest.mark.skipif(shutil.which("yade") is None, reason="YADE is not installed on this machine")
def test_a_real_yade_run_with_the_printed_lines_is_read(tmp_path):
    lines = yade_setup.snippet(str(tmp_path / "out"), prefix="snap", every=10)
    (tmp_path / "scene.py").write_text(lines + SCENE)
    run = subprocess.run(["yade", "-j", "1", "-n", "-x", "scene.py"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300, env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert run.returncode == 0, run.stderr[-2000:]
    files = sorted((tmp_path / "out").glob("snap_*.npz"))
    assert [f.name for f in files] == [f"snap_{i:08d}.npz" for i in (10, 20, 30, 40)]
    ds = fabric.io.read_yade(str(tmp_path / "out" / "snap_*.npz"))
    assert ds.sizes["time"] == 4 and ds.attrs["cell_rate_source"].startswith("YADE")
    np.testing.assert_array_equal(ds["step"].values, [10, 20, 30, 40])
