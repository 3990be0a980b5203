"""fig3_yielding's `deep` preset: the central run continued by sample groups (`groups`), the
central samples' task identity (their archived stores are read back, not recomputed), the
groups' checks, params.json compatibility of a run that extends another (prepare_out, restore),
planned counts per group in `granshear status`, and the analysis of unequal groups with random
starts (table columns, Fig. 3C)."""
import json
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CENTRAL = ROOT / "docs" / "data" / "fig3_central"


@pytest.fixture(scope="module")
def fig3(load_scene):
    return load_scene("fig3_yielding")


def _archived_params():
    return json.loads((CENTRAL / "params.json").read_text())["params"]


def test_deep_grid_is_the_central_run(fig3):
    """deep's grid tasks are the tasks of the archived central run's own params.json, key for key
    (its iteration budget included), and the central preset's up to the budget; the groups add
    tasks only."""
    from granshear.pipeline import BUDGET_KEYS

    deep = {t["key"]: t for t in fig3.tasks_for(dict(fig3.PRESETS["deep"]))}
    archived = fig3.tasks_for(dict(_archived_params()))
    assert len(archived) == 64 and all(deep[t["key"]] == t for t in archived)
    central = fig3.tasks_for(dict(fig3.PRESETS["central"]))
    assert {t["key"] for t in central} == {t["key"] for t in archived}
    for t in central:
        assert {k: v for k, v in deep[t["key"]].items() if k not in BUDGET_KEYS} == t
    new = [t for k, t in deep.items() if k not in {c["key"] for c in central}]
    assert len(new) == 64 and all(t.get("shared_jamming") is True for t in new)
    assert not any("shared_jamming" in t or "snapshot_strains" in t for t in central)


def test_archived_central_records_match_the_deep_tasks(fig3):
    """Every archived central sample's record equals what the deep task records (`prep` and the
    budget aside: the comparison sample_task makes before reusing a store)."""
    from granshear.pipeline import BUDGET_KEYS, SAMPLE_DEFAULTS, _recorded
    from granshear.provenance import to_jsonable
    from granshear.store import Store

    deep = {t["key"]: t for t in fig3.tasks_for(dict(fig3.PRESETS["deep"]))}
    paths = sorted((CENTRAL / "samples").glob("*.h5"))
    assert len(paths) == 64
    for path in paths:
        rec = Store(path, create=False).run_attrs("sample")["params"]
        t = dict(SAMPLE_DEFAULTS, **{k: v for k, v in deep[path.stem].items() if k != "key"})
        want = json.loads(json.dumps(to_jsonable(_recorded(t))))
        drop = ("prep",) + BUDGET_KEYS
        assert {k: v for k, v in rec.items() if k not in drop} == {k: v for k, v in want.items() if k not in drop}, path


def test_central_stores_are_read_back_unchanged(fig3, tmp_path):
    """sample_task with the deep task on a copy of an archived central store returns its stored
    result and writes nothing to it (one sample per P0)."""
    from granshear.pipeline import sample_task
    from granshear.store import Store

    deep = {t["key"]: t for t in fig3.tasks_for(dict(fig3.PRESETS["deep"]))}
    for key in ("P0.01_phig0.6_s0", "P10_phig0.64_s7"):
        path = tmp_path / f"{key}.h5"
        shutil.copy2(CENTRAL / "samples" / f"{key}.h5", path)
        before = path.read_bytes()
        r = sample_task(deep[key], path)
        assert r == Store(CENTRAL / "samples" / f"{key}.h5", create=False).run_attrs("sample")["result"]
        assert path.read_bytes() == before


def test_deep_groups(fig3):
    """The groups as the preset says: counts per (P0, phi_g), seeds, strains, steps, snapshots on
    the new near-jamming samples only, random starts without swap MC, the deep preparations'
    chain bounds."""
    tasks = fig3.tasks_for(dict(fig3.PRESETS["deep"]))
    n = Counter((t["p0"], t["phi_g"]) for t in tasks)
    assert n == {**{(p0, pg): 8 for p0 in (1e-2, 10.0) for pg in (0.60, 0.62, 0.63, 0.64, 0.65, 0.655, None)},
                 (1e-2, 0.60): 16, (1e-2, 0.64): 16}
    assert len({t["key"] for t in tasks}) == len(tasks) == 128
    new = [t for t in tasks if t.get("shared_jamming")]
    for t in new:
        near = t["p0"] < 1
        assert t["step"] == (5e-4 if near else 2e-3)
        assert t["max_strain"] == (0.40 if near and t["phi_g"] in (0.60, None) else 0.25)
        assert t.get("snapshot_strains", []) == (fig3.DEEP_SNAPSHOTS if near else [])
        if t["phi_g"] is None:
            assert t["key"] == f"P{t['p0']:g}_random_s{t['seed']}" and t["seed"] < 8
            assert not {"sweeps", "min_tau", "max_sweeps", "swap_window"} & set(t)
        else:
            # (the chain's bound holds the settled-v2 estimate's upper end: first chunk, its
            # tuning, settling and the settled window)
            bound = t.get("max_sweeps", 8 * t["sweeps"])
            assert t["min_tau"] == 3.0 and bound >= 1.2 * t["sweeps"] + fig3.SETTLED_TAU[1] * fig3.TAU_ALPHA_N1000[
                t["phi_g"]]
    assert sorted({t["seed"] for t in new if t["phi_g"] in (0.60, 0.64)}) == list(range(8, 16))
    assert np.allclose(fig3.DEEP_SNAPSHOTS, np.arange(11) * 0.02)
    # seed outermost: a run stopped early has its groups filled alike
    assert [t["seed"] for t in tasks] == sorted(t["seed"] for t in tasks)
    # one preparation per (phi_g, seed), shared by the P0 values of the new groups
    preps = Counter(fig3.prep_key(t) for t in new)
    assert preps["prep_phig0.65_s3_eos_chain"] == 2 and preps["prep_random_s0"] == 2 and preps["prep_phig0.6_s9"] == 1
    # the 0.65 and 0.655 preparations: seed 0 the independent ladder chain, seeds 1-7 the states of
    # one chain each, 3 tau_alpha apart (chain_spacing: certified at 0.64, docs/swapmc.md)
    for t in new:
        if t["phi_g"] in (0.65, 0.655):
            first = t["seed"] == 0
            assert t.get("chain_spacing") == (None if first else 3.0), t["key"]
            assert t.get("ladder_from") == ({0.65: 0.64, 0.655: 0.65}[t["phi_g"]] if first else None), t["key"]


def _deep_with(fig3, *groups, **top):
    return dict(fig3.PRESETS["deep"], groups=list(groups), **top)


G = dict(phi_g=[0.65], p0=[1e-2], seeds=[0, 2], sweeps=[1000])


@pytest.mark.parametrize("group, words", [
    (dict(G, phi_g="random"), "groups[0].phi_g"),
    (dict(G, phi_g=[0.7]), "groups[0].phi_g"),
    (dict(G, phi_g=[]), "groups[0].phi_g"),
    (dict(G, p0=[-1.0]), "groups[0].p0"),
    (dict(G, seeds=[3, 3]), "groups[0].seeds"),
    (dict(G, seeds=[0, 2.5]), "groups[0].seeds"),
    (dict(G, seeds=8), "groups[0].seeds"),
    (dict(G, sweeps=[1000, 2000]), "groups[0].sweeps"),
    ({k: v for k, v in G.items() if k != "sweeps"}, "groups[0].sweeps must be given for phi_g = 0.65"),
    (dict(G, max_sweeps=[1100]), "groups[0].max_sweeps"),
    (dict(G, max_strain=0.0), "groups[0].max_strain"),
    (dict(G, step=[1.0]), "groups[0].step"),
    (dict(G, p0=[3.0]), "groups[0].step must be given for p0 = 3"),
    (dict(G, snapshot_strains=[0.3]), "groups[0].snapshot_strains"),
    (dict(G, snapshot_strains=[0.0104]), "groups[0].snapshot_strains"),
    (dict(G, shared_jamming="yes"), "groups[0].shared_jamming"),
    (dict(G, phi_start=0.6), "groups[0].phi_start"),
    (dict(phi_g="none", p0=[1e-2], seeds=[0, 2], sweeps=[10]), "groups[0].sweeps"),
    (dict(phi_g="none", p0=[1e-2], seeds=[0, 2], phi_start=1.5), "groups[0].phi_start"),
    (dict(G, swaps=3), "unknown key(s) ['swaps'] in parameter groups[0]"),
    ({k: v for k, v in G.items() if k != "seeds"}, "groups[0] needs seeds"),
    ("0.65", "groups[0] must be a table"),
    (dict(G, phi_g=[0.60], seeds=[0, 2], sweeps=[30000]), "groups[0] makes sample P0.01_phig0.6_s0, which the grid"),
    (dict(G, phi_g=[0.60], seeds=[8, 9], sweeps=[30000], shared_jamming=False, p0=[10.0]),
     "start from one preparation (prep_phig0.6_s8)"),
])
def test_bad_group_input_names_the_key(fig3, group, words):
    groups = [group]
    if "start from one preparation" in words:  # (a second group asks for the same preparation with a search)
        groups = [dict(phi_g=[0.60], p0=[1e-2], seeds=[8, 9], shared_jamming=True), group]
    with pytest.raises(SystemExit) as e:
        fig3.tasks_for(_deep_with(fig3, *groups))
    assert words in str(e.value), str(e.value)


def test_groups_through_set_and_their_type(fig3, capsys):
    """--set groups=[...] (TOML inline tables) replaces the preset's groups; a non-list is refused."""
    assert fig3.main(["--preset", "deep", "--estimate-only", "--set",
                      'groups=[{phi_g="none", p0=[0.01], seeds=[0, 2]}]']) == 0
    text = capsys.readouterr().out
    assert "preset 'deep': 66 samples" in text and "P0 = 0.01, phi_g = none: 2 (0 / 2)" in text
    with pytest.raises(SystemExit) as e:
        fig3.main(["--preset", "deep", "--estimate-only", "--set", "groups=3"])
    assert "groups" in str(e.value)


def test_a_central_folder_continues_as_deep(fig3, tmp_path):
    """prepare_out: a central run folder (its params.json) takes the deep parameters (the groups
    extend it, recorded in `extensions`); another change of the groups is still refused. restore:
    the central archive goes into a deep folder, before or after the deep run started."""
    from granshear.archive import restore_folder
    from granshear.workflow import prepare_out

    arch = tmp_path / "central_archive"
    (arch / "samples").mkdir(parents=True)
    (arch / "params.json").write_text((CENTRAL / "params.json").read_text())
    shutil.copy2(CENTRAL / "samples" / "P10_phig0.64_s7.h5", arch / "samples")
    deep = dict(fig3.PRESETS["deep"], preset="deep")
    # restore first, then the deep run takes the folder over
    out = tmp_path / "deep1"
    restore_folder(arch, out)
    prepare_out(out, deep)
    pj = json.loads((out / "params.json").read_text())
    assert pj["params"]["groups"] == json.loads(json.dumps(deep["groups"]))
    assert pj["extensions"][-1]["preset"] == "deep" and pj["extensions"][-1]["groups"][0] is None
    prepare_out(out, deep)  # (the same again: nothing more to record)
    assert len(json.loads((out / "params.json").read_text())["extensions"]) == 1
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(out, dict(deep, groups=deep["groups"][1:]))
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(out, dict(deep, max_strain=0.3))
    # a group's max_sweeps is a budget (a chain continues when it is raised); its sweeps are not
    more = [dict(g, max_sweeps=[2 * x for x in g["max_sweeps"]]) if "max_sweeps" in g else g for g in deep["groups"]]
    prepare_out(out, dict(deep, groups=more))
    assert json.loads((out / "params.json").read_text())["params"]["groups"][0]["max_sweeps"] == [
        2 * x for x in deep["groups"][0]["max_sweeps"]]
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(out, dict(deep, groups=[dict(deep["groups"][0], sweeps=[5_000_000, 7_000_000])]
                          + deep["groups"][1:]))
    # the deep folder first (a store of its own in it), then the central archive restored into it
    out2 = tmp_path / "deep2"
    prepare_out(out2, deep)
    (out2 / "samples").mkdir()
    (out2 / "samples" / "P0.01_random_s0.h5").write_bytes(b"x")
    r = restore_folder(arch, out2)
    assert [Path(c).name for c in r["copied"]] == ["P10_phig0.64_s7.h5"]
    # a folder of another run is still refused
    out3 = tmp_path / "other"
    prepare_out(out3, dict(deep, groups=[], max_strain=0.3))
    (out3 / "samples").mkdir()
    (out3 / "samples" / "x.h5").write_bytes(b"x")
    with pytest.raises(FileExistsError, match="max_strain"):
        restore_folder(arch, out3)


def test_a_group_redefined_before_it_ran(fig3, tmp_path):
    """A group of a run folder may be redefined (e.g. given eq_rule) while none of its samples is
    stored in the folder and none of its stored preparations would be used by the new definition
    (settled-v2 chains stay in prep/, unused, when eq_rule makes them '_eos' ones); a change that
    keeps a stored preparation's key, or a group with a sample store (finished or not), is
    refused; params.json records which entries were redefined."""
    from granshear.workflow import prepare_out

    deep = dict(fig3.PRESETS["deep"], preset="deep")
    i64 = next(i for i, g in enumerate(deep["groups"]) if g["phi_g"] == [0.64])
    old = [dict(g) for g in deep["groups"]]
    old[i64].pop("eq_rule")
    out = tmp_path / "deep"
    prepare_out(out, dict(deep, groups=old))
    (out / "prep").mkdir()
    (out / "samples").mkdir()
    (out / "prep" / "prep_phig0.64_s8.h5").write_bytes(b"x")  # (a settled-v2 chain of the old 0.64 group)
    (out / "prep" / "prep_phig0.65_s0_eos.h5").write_bytes(b"x")  # (one of the 0.65/0.655 groups')
    new = dict(deep)
    # without the scene's word on what is stored: refused as before
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(out, new)
    prepare_out(out, new, unused=fig3.group_unused(out, new))
    pj = json.loads((out / "params.json").read_text())
    assert pj["params"]["groups"][i64]["eq_rule"] == "settled-eos-v1"
    assert pj["extensions"][-1]["redefined"] == {"groups": [i64]}
    assert (out / "prep" / "prep_phig0.64_s8.h5").is_file()  # (kept, unused)

    def refused(groups):
        with pytest.raises(SystemExit, match="other parameters"):
            prepare_out(out, dict(deep, groups=groups), unused=fig3.group_unused(out, dict(deep, groups=groups)))

    # a change that would reuse the stored 0.65 preparation under other parameters
    other = [dict(g) for g in deep["groups"]]
    other[0] = dict(other[0], sweeps=[5_000_000, 7_000_000])
    refused(other)
    # chain_spacing given to the 0.65/0.655 groups: their first seed's preparation (stored) is the
    # same preparation in both definitions, the later seeds' are new ('_chain'): allowed
    chained = [dict(g) for g in deep["groups"]]
    for j in (0, 1):
        chained[j] = dict(chained[j], chain_spacing=3.0)
    ts = [t for t in fig3.tasks_for(dict(deep, groups=chained)) if t["phi_g"] == 0.65]
    assert {fig3.prep_key(t) for t in ts if t["seed"] == 0} == {"prep_phig0.65_s0_eos"}
    assert all(t.get("chain_spacing") is None for t in ts if t["seed"] == 0)
    assert {fig3.prep_key(t) for t in ts if t["seed"] == 1} == {"prep_phig0.65_s1_eos_chain"}
    assert fig3.group_unused(out, dict(deep, groups=chained))("groups", 0, deep["groups"][0], chained[0])
    # ... but not once the first seed's preparation would change with it (its sweeps)
    changed = dict(chained[0], sweeps=[5_000_000, 7_000_000])
    assert not fig3.group_unused(out, dict(deep, groups=chained))("groups", 0, deep["groups"][0], changed)
    # once a sample of the 0.64 group exists (even unfinished), the group is fixed
    (out / "samples" / "P0.01_phig0.64_s9.h5.tmp.1.x").write_bytes(b"x")
    refused(old)
    # its archive, made before the change, takes the folder after it (params.json records the
    # change as made there); an archive of another definition is still refused
    from granshear.archive import archive_folder

    run2, arch = tmp_path / "deep2", tmp_path / "arch"
    prepare_out(run2, dict(deep, groups=old))
    (run2 / "notes.txt").write_text("a result of the run")  # (a folder with results keeps its params.json history)
    archive_folder(run2, arch)
    prepare_out(run2, new, unused=fig3.group_unused(run2, new))
    archive_folder(run2, arch)
    assert json.loads((arch / "params.json").read_text())["params"]["groups"][i64]["eq_rule"] == "settled-eos-v1"
    pj = json.loads((arch / "params.json").read_text())
    pj["params"]["groups"][i64] = dict(pj["params"]["groups"][i64], sweeps=[123])
    (arch / "params.json").write_text(json.dumps(pj))
    with pytest.raises(FileExistsError, match="archives another run"):
        archive_folder(run2, arch)


def test_status_plans_the_groups(fig3):
    """granshear status: planned samples per (P0, phi_g) and planned preparations from a deep
    params.json equal what tasks_for makes; the per-group counts are printed when groups differ
    in size, random starts named 'none'; work left counts a random-start group too."""
    from granshear.runstatus import (_planned_groups, _planned_preparations, format_status, group_counts,
                                     work_left)

    p = json.loads(json.dumps(dict(fig3.PRESETS["deep"], preset="deep")))  # (as params.json holds it)
    tasks = fig3.tasks_for(dict(fig3.PRESETS["deep"]))
    assert _planned_groups(p) == dict(Counter((t["p0"], t["phi_g"]) for t in tasks))
    preps = {fig3.prep_key(t) for t in tasks if t["phi_g"] is not None or t.get("shared_jamming")}
    assert _planned_preparations(p) == len(preps) == 32 + 16 + 16 + 8
    assert _planned_groups(_archived_params()) == {(a, b): 8 for a in (0.01, 10.0) for b in (0.6, 0.62, 0.63, 0.64)}
    rows = [dict(store="a", stage="finished", p0=0.01, phi_g=None, writer_alive=False),
            dict(store="b", stage="shear", p0=0.01, phi_g=None, strain=0.1, max_strain=0.4, step=5e-4,
                 writer_alive=True),
            dict(store="c", stage="finished", p0=0.01, phi_g=0.6, writer_alive=False)]
    costs = [dict(aqs_seconds=800.0, aqs_steps=800, quench_seconds=100.0), {},
             dict(aqs_seconds=500.0, aqs_steps=500, quench_seconds=50.0)]
    planned = _planned_groups(p)
    gc = group_counts(rows, planned)
    assert gc[0] == dict(p0=0.01, phi_g=None, planned=8, stores=2, finished=1)
    assert [g["phi_g"] for g in gc[:3]] == [None, 0.6, 0.62]
    w = work_left(rows, costs, planned)
    # the random group: 600 steps left at 1 s, 6 more samples at 900 s; phi_g = 0.6: 15 more at 550 s
    assert w["started_hours"] == pytest.approx(600 / 3600)
    assert w["not_started_hours"] * 3600 == pytest.approx(6 * 900 + 15 * 550 + 0)
    assert (0.01, 0.65) in w["groups_without_finished"]
    s = dict(rows=[dict(r, recent_seconds_per_step=1.0) for r in rows], planned=sum(planned.values()), finished=2,
             under_way=1, waiting=0, remaining_hours_under_way=0.1, groups=gc, work_left=w)
    text = format_status(s)
    assert "0.01, none: 1/8" in text and "0.01, 0.6: 1/16" in text and "P0 = 0.01, phi_g = 0.65" in text


def test_estimate_per_group(fig3, tmp_path, capsys):
    """--estimate-only for deep: the grid (the central run) is not new work, finished stores in
    --out are not either; the settled-eos-v1 chains at 0.64-0.655 cost EOS_TAU (13-60) tau_alpha in
    all, at their phi's cost per sweep, and at 0.65-0.655 only seed 0's is independent, the others
    3 tau_alpha each (chain_spacing; no tau_alpha is a lower bound any more); the calendar time is
    at least the work over 2 workers."""
    from granshear.pipeline import estimate_prep_seconds, swap_seconds_per_particle_sweep
    from granshear.store import Store

    p = dict(fig3.PRESETS["deep"])
    e = fig3.group_estimate(p)
    assert e["samples"] == 128 and e["grid"] == 64 and e["todo"] == 64 and e["grid_missing"] == 64
    by = {(g["p0"], g["phi_g"]): g for g in e["groups"]}
    g6 = by[(0.01, 0.6)]
    assert g6["todo"] == 8 and g6["grid"] == 8 and g6["max_strain"] == [0.25, 0.4]
    assert by[(0.01, 0.62)]["hours"] == 0 and by[(10.0, None)]["todo"] == 8
    assert [g["phi_g"] for g in e["groups"][:2]] == [None, 0.6]  # (random starts first, at each P0)
    pr = {r["phi_g"]: r for r in e["preparations"]}
    assert set(pr) == {None, 0.6, 0.64, 0.65, 0.655} and pr[None]["chains"] == 0 and pr[None]["searches"] == 8
    t = next(t for t in fig3.tasks_for(p) if t["key"] == "P0.01_phig0.655_s0")
    # (the 0.655 chains are on the compression ladder, judged by settled-eos-v1: EOS_TAU tau_alpha)
    assert t["ladder_from"] == 0.65 and t["eq_rule"] == "settled-eos-v1" and fig3.TAU_ALPHA_N1000[0.655] == 1.0e6
    # (seed 0 the independent chain, EOS_TAU tau_alpha; seeds 1-7 one chain_spacing = 3 tau_alpha each)
    lo, hi = ((x + 7 * 3.0) * 1.0e6 * swap_seconds_per_particle_sweep(0.655) * 1000 / 3600 for x in (13, 60))
    assert pr[0.655]["swap_hours"] == pytest.approx([lo, hi])
    indep = [8 * x * 1.0e6 * swap_seconds_per_particle_sweep(0.655) * 1000 / 3600 for x in (13, 60)]
    assert pr[0.655]["swap_hours"][0] < indep[0] / 3 and pr[0.655]["swap_hours"][1] < indep[1] / 5
    # (the legacy fixed-factor model of one chain, for scale: below even the chain's lower end)
    assert estimate_prep_seconds(dict(t, shared_jamming=None)) / 3600 < pr[0.655]["swap_hours"][0]
    assert e["low_hours"] == pytest.approx(e["sample_hours"] + sum(r["swap_hours"][0] + r["search_hours"]
                                                                    for r in pr.values()))
    assert fig3.calendar_hours(e, 2) >= e["low_hours"] / 2 and fig3.calendar_hours(e, 2, True) >= e["high_hours"] / 2
    text = fig3.format_group_estimate(e, 2)
    # (every tau_alpha of the table is measured in equilibrium now: swapmc_eos.md)
    assert text.count("a lower bound") == 0 and "days on 2 workers" in text
    # the 0.64 group's settled-eos-v1 chains cost EOS_TAU tau_alpha in all, at 0.64's cost per sweep
    t64 = next(t for t in fig3.tasks_for(p) if t["key"] == "P0.01_phig0.64_s8")
    assert t64["eq_rule"] == "settled-eos-v1" and fig3.EOS_TAU == (13.0, 60.0)
    assert fig3.settled_prep_sweeps(t64) == pytest.approx([13 * 5.1e5, 30_000_000])  # (capped: max_sweeps)
    assert pr[0.64]["swap_hours"] == pytest.approx([x * 8 * swap_seconds_per_particle_sweep(0.64) * 1000 / 3600
                                                    for x in (13 * 5.1e5, 30_000_000)])
    # finished stores in --out: a central sample and a new one, and a finished preparation
    out = tmp_path / "run"
    for sub, key in (("samples", "P0.01_phig0.6_s0"), ("samples", "P0.01_phig0.655_s3"),
                     ("prep", "prep_phig0.655_s3_eos_chain")):
        st = Store(out / sub / f"{key}.h5")
        st.create_run("sample", "sample", {})
        st.finish_run("sample", {})
    e2 = fig3.group_estimate(p, out)
    assert e2["done"] == 2 and e2["todo"] == 63 and e2["grid_missing"] == 63
    pr2 = {r["phi_g"]: r for r in e2["preparations"]}
    assert pr2[0.655]["chains"] == 7 and pr2[0.65]["chains"] == 8  # (prep_phig0.655_s3_eos_chain is made)


def _curve(rng, eps_p, nu, end, step=5e-3, noise=0.01):
    """A peaked stress-strain curve: sigma = (eps/eps_p)^nu exp(nu (1 - eps/eps_p)), its maximum
    1 at eps_p, with multiplicative and additive noise; P rising from 1e-2."""
    e = np.round(np.arange(0.0, end + step / 2, step), 12)
    x = e / eps_p
    s = x ** nu * np.exp(nu * (1 - x)) * (1 + noise * rng.standard_normal(e.size)) + 1e-3 * rng.standard_normal(e.size)
    return e, s, 1e-2 + 0.1 * e


@pytest.fixture(scope="module")
def synthetic(fig3):
    """Groups as a deep run has them, small (1-2 samples: the analysis without resampling, fast):
    random starts at both P0, phi_g = 0.60 near jamming with one sample to 0.25 and one to 0.40,
    0.62 and 0.64 with one sample each, and their analysis."""
    rng = np.random.default_rng(7)
    spec = {(0.01, None): (0.24, 1.1, [0.40, 0.40]), (0.01, 0.60): (0.20, 1.3, [0.25, 0.40]),
            (0.01, 0.62): (0.16, 1.6, [0.25]), (0.01, 0.64): (0.12, 2.0, [0.25]),
            (10.0, None): (0.10, 1.0, [0.25]), (10.0, 0.60): (0.10, 1.0, [0.25, 0.25])}
    groups = {k: [_curve(rng, ep, nu, end) for end in ends] for k, (ep, nu, ends) in spec.items()}
    summaries = [dict(p0=k[0], phi_g=k[1], phi_j=0.66 + 0.01 * i, n_tau=None if k[1] is None else 4.0)
                 for k, cs in groups.items() for i in range(len(cs))]
    p = dict(fig3.PRESETS["deep"])
    results, rows = fig3.analyse_groups(groups, summaries, p)
    return groups, results, rows, p


def test_table_of_unequal_groups_with_random_starts(fig3, synthetic, tmp_path):
    """table.csv: the required columns first, one row per (P0, phi_g), random starts as
    phi_g = none and first within each P0, the sample counts of unequal groups, strain_max the
    end of the strains every sample of the group covers; the longer samples analysed alone."""
    import csv

    groups, results, rows, p = synthetic
    path = fig3.write_table(rows, tmp_path / "table.csv")
    with open(path) as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0])[:len(fig3.TABLE_COLUMNS)] == list(fig3.TABLE_COLUMNS)
    assert {"P0", "phi_j", "eps_peak", "overshoot", "P_end", "eps_Y_spline", "strain_max"} <= set(got[0])
    assert [(r["p0"], r["phi_g"], r["samples"]) for r in got] == [
        ("0.01", "none", "2"), ("0.01", "0.6", "2"), ("0.01", "0.62", "1"), ("0.01", "0.64", "1"),
        ("10.0", "none", "1"), ("10.0", "0.6", "2")]
    by = {(r["P0"], r["phi_g"]): r for r in rows}
    assert by[(0.01, 0.60)]["strain_max"] == pytest.approx(0.25)
    assert by[(0.01, None)]["strain_max"] == pytest.approx(0.4)
    # the peaks where the synthetic curves put them (yield strain: the rising side at 0.98 of the maximum)
    for key, eps_p in (((0.01, None), 0.24), ((0.01, 0.62), 0.16), ((0.01, 0.64), 0.12)):
        assert 0.7 * eps_p < by[key]["eps_Y"] < eps_p, key
    assert all(np.isfinite(float(r["eps_Y_sys"])) for r in got if r["p0"] == "0.01")
    long = fig3.longer_samples(groups, p)
    assert [(r["P0"], r["phi_g"], r["samples"], r["of_samples"]) for r in long] == [(0.01, 0.60, 1, 2)]
    assert long[0]["strain_max"] == pytest.approx(0.4) and 0.14 < long[0]["eps_Y"] < 0.2
    # the claims read the swap-MC groups: the random row does not enter a trend over phi_g
    ann = [r for r in rows if r["phi_g"] is not None]
    assert fig3.claim(ann) and all(r["phi_g"] is not None for r in ann)


def test_fig3c_points(fig3, synthetic, tmp_path):
    """Fig. 3C: Delta eps_Y = eps_Y - eps_Y(0) at Delta phi_g-hat, eps_Y(0) the line through the two
    phi_g closest to phi_MCT (its error propagated), errors stat (+) sys, the random start's point
    apart, the scaled EFT line near jamming only."""
    groups, results, rows, p = synthetic
    pts = fig3.fig3c_points(rows, 0.594)
    near, over = pts
    assert near["p0"] == 0.01 and over["p0"] == 10.0
    by = {(r["P0"], r["phi_g"]): r for r in rows}
    x = (np.array([0.60, 0.62, 0.64]) - 0.594) / 0.594
    ey = np.array([by[(0.01, g)]["eps_Y"] for g in (0.60, 0.62, 0.64)])
    ref = ey[0] + (0 - x[0]) * (ey[1] - ey[0]) / (x[1] - x[0])
    assert near["eps_Y_ref"] == pytest.approx(ref) and np.allclose(near["dphi_hat"], x)
    assert np.allclose(near["delta"], ey - ref)
    tot = [np.hypot(by[(0.01, g)]["eps_Y_err"], by[(0.01, g)]["eps_Y_sys"]) for g in (0.60, 0.62, 0.64)]
    assert np.allclose(near["err"], tot)
    w0, w1 = x[1] / (x[1] - x[0]), -x[0] / (x[1] - x[0])
    assert near["eps_Y_ref_err"] == pytest.approx(np.hypot(w0 * tot[0], w1 * tot[1]))
    assert near["random"][0] == pytest.approx(by[(0.01, None)]["eps_Y"] - ref)
    # synthetic peaks fall with phi_g: Delta eps_Y < 0 beyond phi_MCT, the random start above 0
    assert np.all(near["delta"] < 0) and near["random"][0] > 0
    # EFT: at the measured nu, scaled, zero at phi_MCT by the same reference (near jamming only)
    f = fig3.eft_eps_Y(np.array([by[(0.01, g)]["nu"] for g in (0.60, 0.62, 0.64)]))
    s = near["eft_scale"]
    assert s == pytest.approx(np.sum(ey * f) / np.sum(f ** 2))
    fref = s * (f[0] + (0 - x[0]) * (f[1] - f[0]) / (x[1] - x[0]))
    assert np.allclose(near["eft"][1], s * f - fref) and over["eft"] is None
    # the figure (a random-start panel left of the broken axis) and its report table
    png = fig3.plot_fig3c(pts, p, tmp_path / "fig3c.png")
    assert png.stat().st_size > 10_000
    tab = fig3.fig3c_table(pts)
    assert [(r["P0"], r["φg"]) for r in tab] == [("0.01", "none"), ("0.01", "0.6"), ("0.01", "0.62"), ("0.01", "0.64"),
                                                ("10", "none"), ("10", "0.6")]
    assert json.dumps(fig3.fig3c_json(pts))


def test_fig3c_without_random_starts_or_sys(fig3, tmp_path):
    """Rows without random starts and without eps_Y_sys (older tables): bootstrap errors alone, no
    random panel; a phi_g without eps_Y is named as left out."""
    rows = [dict(P0=0.01, phi_g=g, eps_Y=e, eps_Y_err=0.01, nu=n)
            for g, e, n in ((0.60, 0.17, 1.2), (0.62, 0.15, 1.5), (0.63, float("nan"), 1.6), (0.64, 0.12, 1.9))]
    (d,) = fig3.fig3c_points(rows, 0.594)
    assert d["random"] is None and not d["sys"] and d["left"] == [0.63] and np.allclose(d["err"], 0.01)
    assert fig3.plot_fig3c([d], dict(phi_mct=0.594, n=1000), tmp_path / "c.png").is_file()


def test_tiny_deep_like_run(fig3, tmp_path):
    """The scene end to end at N = 32 (seconds): a grid of one sample, a random-start group and a
    second sample of the grid's phi_g sheared further, with snapshots; table.csv
    holds the random rows and the unequal groups, the report its Fig. 3C and longer-samples sections."""
    import csv

    from granshear.store import Store

    out = tmp_path / "run"
    groups = ('groups=[{phi_g="none", p0=[0.01], seeds=[0, 1], max_strain=0.03, shared_jamming=true}, '
              '{phi_g=[0.5], p0=[0.01], seeds=[1, 2], max_strain=0.03, snapshot_strains=[0.0, 0.02], '
              'shared_jamming=true}]')
    args = ["--preset", "deep", "--serial", "--out", str(out), "--set", "n=32", "--set", "sweeps=300",
            "--set", "min_tau=none", "--set", "phi_g=[0.5]", "--set", "samples=1", "--set", "p0=[0.01]",
            "--set", "max_strain=0.02", "--set", "step=2e-3", "--set", "eps_min=0.004", "--set", "dphi0=1e-3",
            "--set", "dphi_min=1e-5", "--set", groups]
    assert fig3.main(args) == 0
    with open(out / "table.csv") as fh:
        got = [(r["p0"], r["phi_g"], r["samples"], round(float(r["strain_max"]), 9)) for r in csv.DictReader(fh)]
    assert got == [("0.01", "none", "1", 0.03), ("0.01", "0.5", "2", 0.02)]
    report = (out / "report.md").read_text()
    assert "## Fig. 3C" in report and "## Groups whose samples reach different strains" in report
    st = Store(out / "samples" / "P0.01_phig0.5_s1.h5", create=False)
    assert {"step0000000", "step0000010"} <= set(st.run_packings("shear"))
    assert st.run_attrs("sample")["params"]["shared_jamming"] is True
    assert (out / "prep" / "prep_random_s0.h5").is_file()


def test_random_start_phi_j_of_the_archive():
    """fig4's PHI_J_RANDOM_N1000 (its central preset's measured phi_r) are the phi_j of the deep
    run's archived random-start jamming searches, read back (N = 1000, P below the jamming threshold)."""
    import importlib.util

    from granshear.store import Store

    spec = importlib.util.spec_from_file_location("fig4_entropy", ROOT / "workflows" / "fig4_entropy.py")
    f4 = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(f4)
    got = []
    for k in range(8):
        src = ROOT / "docs" / "data" / "fig3_deep" / "prep" / f"prep_random_s{k}.h5"
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copy2(src, Path(tmp) / src.name)
            st = Store(Path(tmp) / src.name, create=False)
            r = st.run_attrs("jamming")["result"]
            assert st.run_attrs("jamming")["params"]["k_v"] == 1000.0
        got.append(float(r["phi_j"]))
    assert got == pytest.approx(list(f4.PHI_J_RANDOM_N1000), abs=1e-7)
    assert f4.PRESETS["central"]["phi_r_measured"] == list(f4.PHI_J_RANDOM_N1000)
    # a J-point below the paper's N = 8000 one (0.655), as smaller systems jam lower
    assert 0.645 < np.mean(got) < 0.655
