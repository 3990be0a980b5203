"""Workflow plumbing: presets < TOML < --set, parameters stored and checked on re-runs, report;
the per-sample pipeline reuses finished stages."""
import json

import numpy as np
import pytest

from granshear.pipeline import sample_task
from granshear.store import Store
from granshear.workflow import prepare_out, resolve_params, scene_parser, write_report

PRESETS = {"small": dict(n=64, phi_g=[0.6, 0.62], p0=1e-2), "big": dict(n=8000, phi_g=[0.6], p0=1e-2)}


def test_preset_toml_and_set_precedence(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("n = 500\nphi_g = [0.58, 0.6]\n")
    ap = scene_parser("doc", PRESETS, "runs/x")
    p, _ = resolve_params(ap, PRESETS, ["--config", str(cfg), "--set", "p0=10.0"])
    assert p == dict(n=500, phi_g=[0.58, 0.6], p0=10.0, preset="small")
    p, _ = resolve_params(ap, PRESETS, ["--preset", "big"])
    assert p["n"] == 8000


def test_unknown_parameter_is_refused(tmp_path):
    ap = scene_parser("doc", PRESETS, "runs/x")
    with pytest.raises(SystemExit, match="unknown parameter"):
        resolve_params(ap, PRESETS, ["--set", "nn=3"])


def test_params_stored_and_rerun_with_other_params_refused(tmp_path):
    out = prepare_out(tmp_path / "o", dict(n=64, preset="small"))
    stored = json.loads((out / "params.json").read_text())
    assert stored["params"]["n"] == 64 and "git" in stored["provenance"]
    prepare_out(tmp_path / "o", dict(n=64, preset="small"))  # same: fine
    # no result in the folder yet (a command that failed early): params.json binds nothing
    prepare_out(tmp_path / "o", dict(n=65, preset="small"))
    assert json.loads((out / "params.json").read_text())["params"]["n"] == 65
    prepare_out(tmp_path / "o", dict(n=64, preset="small"))
    (out / "samples").mkdir()
    (out / "samples" / "s0.h5").write_bytes(b"a result")
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(tmp_path / "o", dict(n=65, preset="small"))
    # the sample count may change (whole samples added or left out); params.json records it
    prepare_out(tmp_path / "o", dict(n=64, preset="small", samples=3))
    prepare_out(tmp_path / "o", dict(n=64, preset="small", samples=2))
    stored = json.loads((out / "params.json").read_text())
    assert stored["params"]["samples"] == 2 and stored["count_changes"][-1] == {"samples": [3, 2]}
    with pytest.raises(SystemExit, match="other parameters.*'n'"):
        prepare_out(tmp_path / "o", dict(n=65, preset="small", samples=2))
    assert json.loads((out / "params.json").read_text())["params"]["n"] == 64  # nothing lost
    rep = write_report(out, "T", {"n": 64}, [("A", "text", [], [dict(a=1.0, b="x")])])
    assert "| a | b |" in rep.read_text()


def test_sample_pipeline_reuses_finished_stages(tmp_path):
    task = dict(key="s", n=24, d=3, phi_g=None, phi_start=0.62, max_strain=0.02, step=2e-3, dphi0=1e-3,
                dphi_min=1e-5)
    a = sample_task(task, tmp_path / "s.h5")
    st = Store(tmp_path / "s.h5", create=False)
    assert {"quench", "shear", "sample"} <= set(st.runs()) and st.run_attrs("sample")["complete"]
    t_q = st.run_attrs("quench")["provenance"]["time"]
    b = sample_task(task, tmp_path / "s.h5")
    assert st.run_attrs("quench")["provenance"]["time"] == t_q  # quench not redone
    assert b["phi_j"] == a["phi_j"] and b["stress_max"] == a["stress_max"] and b["n_steps"] == 10
    with pytest.raises(ValueError, match="unknown sample parameter"):
        sample_task(dict(task, bogus=1), tmp_path / "t.h5")


def test_shared_preparation_is_the_same_chain(tmp_path):
    """A sample started from a shared swap-MC preparation (task key ``prep``, as fig3 does for
    its P0 values) equals the sample that runs the chain itself, bit for bit; a preparation made
    with other parameters is not used."""
    from granshear.pipeline import prepare_task

    base = dict(n=32, d=3, phi_g=0.50, sweeps=200, seed=3, max_strain=0.004, step=2e-3, dphi0=1e-3, dphi_min=1e-5,
                dphi_p=1e-3)
    prepare_task(dict(key="p", **{k: base[k] for k in ("n", "d", "phi_g", "sweeps", "seed")}), tmp_path / "p.h5")
    own = sample_task(dict(base, key="a"), tmp_path / "a.h5")
    shared = sample_task(dict(base, key="b", prep=str(tmp_path / "p.h5")), tmp_path / "b.h5")
    sa, sb = Store(tmp_path / "a.h5", create=False), Store(tmp_path / "b.h5", create=False)
    np.testing.assert_array_equal(sa.read_packing("swapmc").positions, sb.read_packing("swapmc").positions)
    assert sb.run_attrs("swapmc")["copied_from"] == str(tmp_path / "p.h5")
    assert "copied_from" not in sa.run_attrs("swapmc")
    assert shared["phi_j"] == own["phi_j"] and shared["stress_max"] == own["stress_max"]
    assert shared["compressibility"] == own["compressibility"]
    other = sample_task(dict(base, key="c", sweeps=100, prep=str(tmp_path / "p.h5")), tmp_path / "c.h5")
    assert "copied_from" not in Store(tmp_path / "c.h5", create=False).run_attrs("swapmc")
    assert other["compressibility"] != own["compressibility"]
