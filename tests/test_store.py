"""HDF5 store: schema, provenance, refusal to overwrite, kill safety."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from granshear.packing import random_packing
from granshear.store import SCHEMA_VERSION, StepLogWriter, Store


def test_packing_roundtrip_and_provenance(tmp_path):
    st = Store(tmp_path / "s.h5")
    p = random_packing(20, 3, 0.3, seed=1)
    st.write_packing("a", p)
    q = st.read_packing("a")
    assert np.array_equal(q.positions, p.positions) and np.array_equal(q.diameters, p.diameters)
    assert q.info["seed"] == 1
    import json

    with st.read() as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION
        prov = json.loads(f["packings/a"].attrs["provenance"])
    assert {"packages", "git", "time", "host"} <= set(prov)
    assert prov["packages"]["numpy"] == np.__version__


def test_refuses_overwrite_and_keeps_data(tmp_path):
    st = Store(tmp_path / "s.h5")
    p = random_packing(20, 3, 0.3, seed=1)
    st.write_packing("a", p)
    before = (tmp_path / "s.h5").read_bytes()
    with pytest.raises(FileExistsError, match="overwrite"):
        st.write_packing("a", random_packing(20, 3, 0.3, seed=2))
    assert (tmp_path / "s.h5").read_bytes() == before
    st.create_run("r", "test", {"x": 1})
    with pytest.raises(FileExistsError, match="run 'r' exists"):
        st.create_run("r", "test", {"x": 2})


def test_foreign_file_untouched(tmp_path):
    f = tmp_path / "foreign.h5"
    f.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(ValueError, match="not a readable HDF5"):
        Store(f)
    assert f.read_bytes() == b"not an hdf5 file at all"
    g = tmp_path / "other.h5"
    with h5py.File(g, "w") as h:
        h["x"] = 1
    with pytest.raises(ValueError, match="schema"):
        Store(g)


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_directory(tmp_path):  # pragma: no cover - CI runs as root
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    with pytest.raises(PermissionError, match="not writable"):
        Store(d / "s.h5")


def test_unwritable_path_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(PermissionError, match="cannot create the output directory"):
        Store(blocker / "sub" / "s.h5")


def test_log_append_and_failed_transaction_rolls_back(tmp_path):
    st = Store(tmp_path / "s.h5")
    st.create_run("r", "test", {})
    st.append_log("r", {"a": np.arange(3), "b": np.ones(3)})
    st.append_log("r", {"a": np.arange(3, 5), "b": np.zeros(2)})
    assert st.run_attrs("r")["last_complete_step"] == 4
    with pytest.raises(ValueError, match="equal lengths"):
        st.append_log("r", {"a": np.arange(2), "b": np.ones(3)})
    log = st.read_log("r")
    assert np.array_equal(log["a"], np.arange(5)) and st.run_attrs("r")["last_complete_step"] == 4
    assert not (tmp_path / "s.h5.tmp").exists()


def test_text_log_column_refuses_to_truncate(tmp_path):
    """A text column is fixed-width (its first rows'): a longer value appended later is refused,
    not cut (a quench's log grows by checkpoints: 'jam' first, 'compress' later)."""
    st = Store(tmp_path / "s.h5")
    st.create_run("r", "test", {})
    st.append_log("r", {"phase": np.array([b"jam", b"jam"])})
    with pytest.raises(ValueError, match="at most 3 bytes: appending b'compress' would truncate it"):
        st.append_log("r", {"phase": np.array([b"compress"])})
    st.append_log("r", {"phase": np.array([b"j"])})
    assert st.read_log("r")["phase"].tolist() == [b"jam", b"jam", b"j"]


def test_step_log_writer_batches(tmp_path):
    st = Store(tmp_path / "s.h5")
    st.create_run("r", "t", {})
    w = StepLogWriter(st, "r", every=4, seconds=1e9)
    for i in range(10):
        w.add({"i": i})
    assert st.run_attrs("r")["last_complete_step"] == 7  # two flushes of 4
    w.flush()
    assert np.array_equal(st.read_log("r")["i"], np.arange(10))


def test_kill_during_writes_never_corrupts(tmp_path):
    """A writer killed with SIGKILL at random moments leaves a readable store whose log ends at
    a complete step and whose columns have equal lengths."""
    path = tmp_path / "k.h5"
    script = textwrap.dedent(f"""
        import numpy as np
        from granshear.store import Store
        st = Store({str(path)!r})
        st.create_run("r", "t", {{}})
        i = 0
        while True:
            st.append_log("r", {{"a": np.full(50, i), "b": np.arange(50) + 50 * i}})
            i += 1
    """)
    for delay in (0.5, 0.9, 1.3):
        if path.exists():
            path.unlink()
        proc = subprocess.Popen([sys.executable, "-c", script])
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if not path.exists():
            continue
        st = Store(path)
        if not st.has_run("r"):
            continue
        log = st.read_log("r")
        last = st.run_attrs("r")["last_complete_step"]
        if log:
            assert len(log["a"]) == len(log["b"]) == last + 1
            assert np.array_equal(log["b"], np.arange(last + 1))


def test_read_packing_ref_resolves_names_and_run_snapshots(tmp_path):
    st = Store(tmp_path / "s.h5")
    a, b = random_packing(10, 3, 0.3, seed=1), random_packing(10, 3, 0.3, seed=2)
    st.write_packing("start", a)
    st.create_run("r", "t", {})
    st.finish_run("r", {}, snapshots={"final": b})
    assert np.array_equal(st.read_packing_ref("start").positions, a.positions)
    assert np.array_equal(st.read_packing_ref("r/final").positions, b.positions)
    with pytest.raises(KeyError, match="run 'r' has no packing 'nope'"):
        st.read_packing_ref("r/nope")
    with pytest.raises(KeyError, match="no packing 'missing'"):
        st.read_packing_ref("missing")
