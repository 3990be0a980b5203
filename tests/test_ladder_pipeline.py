"""The compression ladder in the pipeline (`ladder_from`, `ladder_prep`) and in fig3's groups:
a preparation that starts from the compressed, equilibrated preparation of the rung below (same
seed), made after it; its identity; and the refusals. N = 64 fluid states at phi = 0.50-0.52 (tau_alpha ~ 400 sweeps; seconds)."""
from pathlib import Path

import pytest

from granshear.pipeline import prepare_task
from granshear.store import Store
from granshear.swapmc import compress
from granshear.swapmc.chain import packing_digest

ROOT = Path(__file__).resolve().parents[1]
T = dict(n=64, d=3, sweeps=2000, swap_window=0.2, min_tau=3.0, max_sweeps=200_000)


@pytest.fixture(scope="module")
def fig3(load_scene):
    return load_scene("fig3_yielding")


@pytest.fixture(scope="module")
def rung(tmp_path_factory):
    """The rung below: an equilibrated preparation at phi_g = 0.50, seed 0."""
    path = tmp_path_factory.mktemp("ladder") / "prep_phig0.50_s0.h5"
    prepare_task(dict(T, phi_g=0.50, seed=0, key="prep_phig0.50_s0"), path)
    return path


def _final(path):
    st = Store(path, create=False)
    return st.read_packing(st.run_attrs("swapmc")["result"]["chunks"][-1])


def test_ladder_preparation_starts_from_the_rung_below(rung, tmp_path):
    path = tmp_path / "prep_phig0.52_s0.h5"
    task = dict(T, phi_g=0.52, seed=0, ladder_from=0.50, ladder_prep=str(rung), key="prep_phig0.52_s0")
    summary = prepare_task(task, path)
    assert summary["swapmc_rule"] == "settled-v2" and summary["lasted_many_tau"]
    a = Store(path, create=False).run_attrs("swapmc")
    start = compress(_final(rung), 0.52, seed=0)
    assert a["params"]["start"] == dict(digest=packing_digest(start), phi_from=pytest.approx(0.50))
    # read back as it is (ladder_prep is a location: another path to the same rung is the same task)
    moved = tmp_path / "elsewhere.h5"
    moved.write_bytes(Path(rung).read_bytes())
    again = prepare_task(dict(task, ladder_prep=str(moved)), path)
    assert again["tau_alpha"] == summary["tau_alpha"]
    # the same store asked for a grown chain: refused, naming both starts
    with pytest.raises(ValueError, match="ladder_from|rung"):
        prepare_task(dict(T, phi_g=0.52, seed=0, key="prep_phig0.52_s0"), path)


@pytest.mark.parametrize("change, words", [
    (dict(ladder_prep=None), "needs ladder_prep"),
    (dict(ladder_from=0.52), "ladder_from"),
    (dict(ladder_from=0.55), "ladder_from"),
    (dict(min_tau=None), "needs min_tau"),
    (dict(seed=1), "not the rung below"),
    (dict(ladder_from=0.48), "not the rung below"),
])
def test_ladder_refusals(rung, tmp_path, change, words):
    task = dict(T, phi_g=0.52, seed=0, ladder_from=0.50, ladder_prep=str(rung), key="x")
    task.update(change)
    with pytest.raises(ValueError, match=words):
        prepare_task(task, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists() or not Store(tmp_path / "x.h5", create=False).has_run("swapmc")


def test_fig3_groups_make_the_rungs_in_order(fig3, tmp_path):
    """with_shared_preps: a ladder group's preparations run after the rung they start from (stages),
    point at it (ladder_prep), and a finished rung in prep/ is reused, not remade."""
    # (the grid's chains are bounded by 8 x sweeps: 16000 sweeps, ~40 tau_alpha at phi = 0.50)
    p = dict(fig3.PRESETS["deep"], n=64, phi_g=[0.50], samples=2, sweeps=2000, min_tau=3.0, p0=[1e-2], step=5e-4,
             groups=[dict(phi_g=[0.52], p0=[1e-2], seeds=[0, 2], sweeps=[2000], max_sweeps=[200_000],
                          ladder_from=[0.50], shared_jamming=False)])
    tasks = fig3.tasks_for(p)
    ladder = [t for t in tasks if t["phi_g"] == 0.52]
    assert len(ladder) == 2 and all(t["ladder_from"] == 0.50 for t in ladder)
    assert not any("ladder_from" in t for t in tasks if t["phi_g"] == 0.50)
    calls = []

    def run(fn, ts, where, name):
        calls.append(sorted(t["key"] for t in ts))
        return [fn(t, Path(where) / f"{t['key']}.h5") for t in ts]

    out = tmp_path / "run"
    got = fig3.with_shared_preps(tasks, out, run)
    assert calls == [["prep_phig0.5_s0", "prep_phig0.5_s1"], ["prep_phig0.52_s0", "prep_phig0.52_s1"]]
    for t in got:
        if t["phi_g"] == 0.52:
            assert t["ladder_prep"] == str(out / "prep" / f"prep_phig0.5_s{t['seed']}.h5")
            a = Store(t["prep"], create=False).run_attrs("swapmc")
            want = compress(_final(t["ladder_prep"]), 0.52, seed=t["seed"])
            assert a["params"]["start"]["digest"] == packing_digest(want)
    # the 0.50 samples finished elsewhere (not to do): their rungs in prep/ are read, not remade
    calls.clear()
    fig3.with_shared_preps(ladder, out, run)
    assert calls == [["prep_phig0.52_s0", "prep_phig0.52_s1"]]
    # a rung that no task makes and prep/ lacks: refused, naming it
    (out / "prep" / "prep_phig0.5_s1.h5").unlink()
    with pytest.raises(SystemExit, match="prep_phig0.5_s1"):
        fig3.with_shared_preps(ladder, out, run)


@pytest.mark.parametrize("group, words", [
    (dict(phi_g=[0.52], p0=[1e-2], seeds=[0, 2], sweeps=[1000], ladder_from=[0.60]), "groups[0].ladder_from"),
    (dict(phi_g=[0.52], p0=[1e-2], seeds=[0, 2], sweeps=[1000], ladder_from=[0.5, 0.52]), "groups[0].ladder_from"),
    (dict(phi_g="none", p0=[1e-2], seeds=[0, 2], ladder_from=0.5), "groups[0].ladder_from"),
])
def test_bad_ladder_group_names_the_key(fig3, group, words):
    with pytest.raises(SystemExit) as e:
        fig3.tasks_for(dict(fig3.PRESETS["deep"], groups=[group]))
    assert words in str(e.value)


def test_only_selects_preparations_and_their_rungs(fig3, tmp_path, capsys):
    """--prepare-only --only: the matching preparations and the rungs below them, nothing else;
    a chain state takes the states before it along, and their first's ladder rungs."""
    tasks = fig3.tasks_for(dict(fig3.PRESETS["deep"]))
    keys = {fig3.prep_key(t) for t in tasks if fig3._is_rung_of(t, tasks, {"prep_phig0.655_s0_eos"})}
    assert keys == {"prep_phig0.65_s0_eos", "prep_phig0.64_s0"}  # (0.64 s0: the central run's, no eq_rule)
    keys = {fig3.prep_key(t) for t in tasks if fig3._is_rung_of(t, tasks, {"prep_phig0.655_s2_eos_chain"})}
    assert keys == {"prep_phig0.655_s1_eos_chain", "prep_phig0.655_s0_eos", "prep_phig0.65_s0_eos",
                    "prep_phig0.64_s0"}
    with pytest.raises(SystemExit, match="matches no sample"):  # (without --prepare-only: sample keys)
        fig3.main(["--preset", "deep", "--only", "prep_phig0.65_s0", "--out", str(tmp_path / "a")])
    with pytest.raises(SystemExit, match="runs nothing"):
        fig3.main(["--preset", "deep", "--only", "P10_*", "--analyse-finished", "--out", str(tmp_path / "a")])
    with pytest.raises(SystemExit, match="matches no preparation"):
        fig3.main(["--preset", "deep", "--prepare-only", "--only", "prep_phig0.7*", "--out", str(tmp_path / "b")])


def test_fig3_group_eq_rule(fig3, tmp_path, monkeypatch):
    """groups[].eq_rule = 'settled-eos-v1': refused where no bracketed Z is tabulated (naming the
    key); with one, its preparations are their own (key suffix _eos), judged by the EOS rule, and
    a ladder rung below is the one with the same rule where the run makes it, else the plain one."""
    from granshear.swapmc import eos

    g = dict(phi_g=[0.52], p0=[1e-2], seeds=[0, 1], sweeps=[2000], max_sweeps=[200_000], ladder_from=[0.50],
             shared_jamming=False, eq_rule="settled-eos-v1")
    p = dict(fig3.PRESETS["deep"], n=64, phi_g=[0.50], samples=1, sweeps=2000, min_tau=3.0, p0=[1e-2], step=5e-4,
             groups=[g])
    with pytest.raises(SystemExit, match=r"groups\[0\]\.eq_rule .*no bracketed equilibrium Z for N = 64"):
        fig3.tasks_for(p)
    with pytest.raises(SystemExit, match=r"groups\[0\]\.eq_rule"):
        fig3.tasks_for(dict(p, groups=[dict(g, eq_rule="settled-v9")]))
    # (a fluid state point, where settled-v2 chains agree with BMCSL: BMCSL stands in for the bracket)
    from granshear.swapmc import grow
    from granshear.swapmc.pressure import bmcsl

    z = float(bmcsl(0.52, grow(64, 3, 0.52, seed=0).diameters))
    monkeypatch.setitem(eos.BRACKETED_Z, (64, 3, 0.52, 0.2), dict(z=z, z_err=0.3, chains=["test"], source="test"))
    tasks = fig3.tasks_for(p)
    eos_tasks = [t for t in tasks if t["phi_g"] == 0.52]
    assert [fig3.prep_key(t) for t in eos_tasks] == ["prep_phig0.52_s0_eos"]
    assert fig3.rung_below(eos_tasks[0], lambda k: False) == "prep_phig0.5_s0"
    assert fig3.rung_below(dict(eos_tasks[0], ladder_from=0.52), lambda k: k.endswith("_eos")) == "prep_phig0.52_s0_eos"
    got = fig3.with_shared_preps(tasks, tmp_path / "run", lambda fn, ts, where, name: [
        fn(t, Path(where) / f"{t['key']}.h5") for t in ts])
    t = [u for u in got if u["phi_g"] == 0.52][0]
    assert t["prep"].endswith("prep_phig0.52_s0_eos.h5") and t["ladder_prep"].endswith("prep_phig0.5_s0.h5")
    a = Store(t["prep"], create=False).run_attrs("swapmc")
    assert a["params"]["rule"]["name"] == "settled-eos-v1" and a["params"]["rule"]["z_eq"] == z
    assert a["result"]["status"] == 0, a["result"]["message"]
