"""One exception hierarchy (fabric.errors): every error the package raises on purpose is a
FabricError and keeps the built-in base it had, raised by the real readers and analyses."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import xarray as xr

import fabric
import fabric.io
from fabric import errors
from fabric.analyses import rolling_sliding, tensors

#: class -> the built-in base callers may still catch
BASES = {
    "ContractError": ValueError,
    "MissingVariable": KeyError,
    "UnknownParticles": KeyError,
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


def test_validate_raises_missing_variable_listing_every_problem():
    """A missing variable is a MissingVariable (names: the missing ones); the one message
    still lists every problem, another variable's dtype too."""
    ds = fabric.data.load_sample().drop_vars(["spin_p", "arm_q"])
    ds["active"] = ds["active"].astype(np.float64)
    with pytest.raises(fabric.MissingVariable) as caught:
        fabric.validate(ds)
    err = caught.value
    assert isinstance(err, fabric.ContractError) and isinstance(err, KeyError)
    assert set(err.names) == {"spin_p", "arm_q"}
    message = str(err)
    assert "missing variable 'arm_q'" in message and "missing variable 'spin_p'" in message
    assert "variable 'active' has dtype float64; expected bool" in message


def test_validate_without_missing_variables_is_a_plain_contract_error():
    ds = fabric.data.load_sample()
    ds["active"] = ds["active"].astype(np.float64)
    with pytest.raises(fabric.ContractError, match="variable 'active' has dtype float64") as caught:
        fabric.validate(ds)
    assert not isinstance(caught.value, KeyError)


def test_unknown_particle_ids_are_named():
    from fabric.contacts import particle_index

    ds = fabric.data.load_sample()
    known = ds["particle"].values
    ids = xr.DataArray(np.array([known[0], 10**9, known[-1], -7, 10**9]), dims="contact")
    with pytest.raises(fabric.UnknownParticles, match=r"not in the particle coordinate: -7, 1000000000$") as caught:
        particle_index(ds, ids)
    assert isinstance(caught.value, KeyError) and isinstance(caught.value, fabric.ContractError)
    assert caught.value.ids == (-7, 10**9)
    again = pickle.loads(pickle.dumps(caught.value))
    assert type(again) is fabric.UnknownParticles and again.ids == (-7, 10**9) and str(again) == str(caught.value)
    np.testing.assert_array_equal(known[particle_index(ds, ds["p"]).values], ds["p"].values)
