"""One exception hierarchy (fabric.errors): every error the package raises on purpose is a
FabricError and keeps the built-in base it had, raised by the real readers and analyses."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import fabric
import fabric.io
from fabric import errors
from fabric.analyses import rolling_sliding, tensors

#: class -> the built-in base callers may still catch
BASES = {
    "ContractError": ValueError,
    "MissingVariable": KeyError,
    "DumpError": ValueError,
    "LogError": ValueError,
    "YadeError": ValueError,
    "MercuryError": ValueError,
    "FrameError": ValueError,
    "ArchiveError": ValueError,
    "ArchiveBusy": TimeoutError,
    "ExportError": ValueError,
    "BandError": ValueError,
}

#: where each class was defined before fabric.errors, and must still be found
OLD_HOMES = {
    "ContractError": "fabric.checks",
    "FabricWarning": "fabric.checks",
    "DumpError": "fabric.io.dump",
    "DumpWarning": "fabric.io.dump",
    "LogError": "fabric.io.lammps_log",
    "ArchiveError": "fabric.io.archive",
    "ArchiveBusy": "fabric.io.locking",
    "MercuryError": "fabric.io.mercury",
    "FrameError": "fabric.io.frames",
    "ExportError": "fabric.io.vtk",
}


@pytest.mark.parametrize("name", sorted(BASES))
def test_every_error_is_a_fabric_error_with_its_old_base(name):
    cls = getattr(errors, name)
    assert issubclass(cls, fabric.FabricError) and issubclass(cls, BASES[name])
    assert getattr(fabric, name) is cls
    assert issubclass(errors.MissingVariable, fabric.ContractError)
    assert issubclass(errors.LogError, fabric.DumpError)
    assert issubclass(fabric.DumpWarning, fabric.FabricWarning)


@pytest.mark.parametrize("name", sorted(OLD_HOMES))
def test_the_old_names_are_the_same_classes(name):
    import importlib

    assert getattr(importlib.import_module(OLD_HOMES[name]), name) is getattr(fabric, name)


def test_io_exports_its_errors():
    for name in ("DumpError", "LogError", "YadeError", "MercuryError", "FrameError", "ArchiveError",
                 "ArchiveBusy", "ExportError"):
        assert getattr(fabric.io, name) is getattr(errors, name) and name in fabric.io.__all__


def test_yade_reader_raises_a_named_error(tmp_path):
    not_npz = tmp_path / "snap_0.npz"
    not_npz.write_text("ITEM: TIMESTEP\n0\n")
    with pytest.raises(fabric.YadeError, match=r"snap_0.npz: not a YADE snapshot"):
        fabric.io.read_yade(not_npz)
    partial = tmp_path / "partial.npz"
    np.savez(partial, time=0.0, id=np.arange(3))
    with pytest.raises(fabric.FabricError, match="not a complete YADE recorder snapshot"):
        fabric.io.read_yade(partial)


@pytest.fixture(scope="module")
def sample():
    return fabric.data.load_sample().isel(time=slice(0, 3))


def test_a_missing_variable_is_a_contract_error_and_a_key_error(sample):
    for call, names in ((lambda: tensors.fabric_tensor(sample.drop_vars("normal"), "normal"), ["normal"]),
                        (lambda: tensors.fabric_tensor(sample.drop_vars("arm_q"), "branch"), ["arm_q"]),
                        (lambda: rolling_sliding.fractions(sample), ["sliding"])):
        with pytest.raises(fabric.ContractError) as info:
            call()
        err = info.value
        assert isinstance(err, KeyError) and isinstance(err, fabric.MissingVariable)
        assert err.names == tuple(names)
        # the message reads as a sentence, not as a quoted key (KeyError's own str)
        assert str(err).startswith(("fabric_tensor", "comparing")) and str(names) in str(err)
    with pytest.raises(KeyError, match="fabric_tensor.kind='normal'. needs the variables .'normal'.; the dataset has"):
        tensors.fabric_tensor(sample.drop_vars("normal"), "normal")


def test_errors_with_fields_survive_pickle():
    err = pickle.loads(pickle.dumps(fabric.MissingVariable("x needs the variables ['a']", ["a"])))
    assert type(err) is fabric.MissingVariable and err.names == ("a",) and str(err) == "x needs the variables ['a']"
    err = pickle.loads(pickle.dumps(fabric.ExportError("stride", "must be at least 1")))
    assert (err.option, err.message, str(err)) == ("stride", "must be at least 1", "stride: must be at least 1")


def test_one_except_catches_the_readers_and_the_archive(tmp_path):
    text = tmp_path / "notes.nc"
    text.write_text("not netCDF")
    with pytest.raises(fabric.FabricError, match="is not a fabric archive"):
        fabric.open_archive(text)
    dump = tmp_path / "atoms.dump"
    dump.write_text("ITEM: TIMESTEP\nzero\n")
    with pytest.raises(fabric.FabricError):
        fabric.io.read_lammps(dump, dump, dt=1.0)
