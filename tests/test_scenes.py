"""The workflow scenes of issue 8 (workflows/*.py): the --estimate-only path of every preset and
the argument parsing (presets < --config TOML < --set). The scenes themselves are not run here
(minutes each); their small presets are run by hand (docs/workflows.md)."""
import csv
import importlib.util
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

WF = Path(__file__).resolve().parents[1] / "workflows"
SCENES = ["fig3_yielding", "quickstart", "fig4_entropy", "s13_reversibility", "s14_overcompressed", "s15_mechanical_annealing",
          "s9_contact_angles", "s16_2d"]


def load(name):
    if str(WF) not in sys.path:
        sys.path.insert(0, str(WF))
    spec = importlib.util.spec_from_file_location(f"scene_{name}", WF / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", SCENES)
def test_estimate_only_every_preset(name, capsys, tmp_path):
    mod = load(name)
    assert {"small", "paper"} <= set(mod.PRESETS)
    costs = {}
    for preset in sorted(mod.PRESETS):  # every preset a user can name, not only the two ends
        out = tmp_path / preset
        assert mod.main(["--preset", preset, "--estimate-only", "--out", str(out)]) == 0
        text = capsys.readouterr().out
        assert "estimated cost" in text and "core-hours" in text
        assert not out.exists()  # nothing written by an estimate
        cost = text.split("estimated cost: ")[1].split(" core-hours")[0]
        costs[preset] = float(cost.split("(")[-1]) if "(" in cost else float(cost)  # "~3.1 core-minutes (0.051"
    assert 0 < costs["small"] < costs["paper"]
    assert costs["small"] * 3600 < 3 * 3600  # the small preset is minutes, not hours
    small, paper = mod.PRESETS["small"], mod.PRESETS["paper"]
    assert small["n"] <= 128 and paper["n"] >= 2000


@pytest.mark.parametrize("name", SCENES)
def test_argument_parsing(name, tmp_path, capsys):
    from granshear.workflow import resolve_params, scene_parser

    mod = load(name)
    ap = scene_parser(mod.__doc__, mod.PRESETS, "runs/x")
    cfg = tmp_path / "c.toml"
    cfg.write_text("n = 48\n")
    p, args = resolve_params(ap, mod.PRESETS, ["--config", str(cfg), "--set", "samples=1", "--serial"])
    assert p["n"] == 48 and p["samples"] == 1 and p["preset"] == "small" and args.serial
    tasks = mod.tasks_for(p)
    assert tasks and all(t["n"] == 48 for t in tasks)
    assert len({t["key"] for t in tasks}) == len(tasks)
    with pytest.raises(SystemExit, match="unknown parameter"):
        resolve_params(ap, mod.PRESETS, ["--set", "no_such_key=1"])
    with pytest.raises(SystemExit):
        resolve_params(ap, mod.PRESETS, ["--preset", "nonexistent"])
    capsys.readouterr()


def test_sample_tasks_are_valid_pipeline_tasks():
    """Every key a scene passes to granshear.pipeline.sample_task is one it knows."""
    from granshear.pipeline import SAMPLE_DEFAULTS

    extra = {"fig4_entropy": {"dec_steps", "unjammed"}, "s15_mechanical_annealing": {"kind", "strain_max", "anneal_step",
                                                                         "max_cycles", "e_jam"}}
    for name in SCENES:
        mod = load(name)
        for t in mod.tasks_for(dict(mod.PRESETS["small"], preset="small")):
            assert set(t) - {"key"} - set(SAMPLE_DEFAULTS) <= extra.get(name, set()), name


def test_scene_specifics():
    f4 = load("fig4_entropy")
    p = dict(f4.PRESETS["small"], preset="small")
    strains = f4.snapshot_strains(p)
    assert strains[0] == 0 and abs(strains[-1] - p["max_strain"]) < 1e-12
    sched = f4._schedule(f4.PAPER_DEC)
    assert [sched(P) for P in (2.0, 0.5, 0.1, 0.01)] == [-1e-4, -2.5e-5, -5e-6, -1e-6]  # SM S6
    assert f4.PRESETS["paper"]["phi_r"] == 0.655
    s16 = load("s16_2d")
    assert all(t["d"] == 2 for t in s16.tasks_for(s16.PRESETS["paper"]))
    assert sorted(s16.PRESETS["paper"]["p0"]) == [1e-2, 1e2] and s16.PRESETS["paper"]["n"] == 4000
    with pytest.raises(SystemExit):
        s16.main(["--set", "d=3", "--estimate-only"])
    s14 = load("s14_overcompressed")
    assert all(t["p0"] == 10.0 for t in s14.tasks_for(dict(s14.PRESETS["paper"])))
    s13 = load("s13_reversibility")
    assert s13.PRESETS["paper"]["eps_r"] == [0.06, 0.08, 0.10, 0.11, 0.12, 0.13, 0.14, 0.18]
    t = s13.tasks_for(s13.PRESETS["small"])[0]
    assert t["max_strain"] == max(s13.PRESETS["small"]["eps_r"]) and t["snapshot_strains"]
    s9 = load("s9_contact_angles")
    assert s9.PRESETS["paper"]["strains"] == [0.0, 0.05, 0.1]


def test_fig4_unjammed_snapshots_are_lower_bounds(tmp_path):
    """fig4: a decompression whose input was already unjammed (phi_j NaN, phi_j_lower) is collected
    as a lower bound, kept out of the phi_j averages, listed, and drawn as an upward triangle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from granshear.packing import Packing
    from granshear.store import Store

    f4 = load("fig4_entropy")
    p = dict(f4.PRESETS["small"], preset="small", phi_g=[0.6], samples=2)
    (tmp_path / "samples").mkdir()
    rng = np.random.default_rng(0)
    eps = np.linspace(0, 0.1, 21)
    for k, t in enumerate(f4.tasks_for(p)):
        st = Store(tmp_path / "samples" / f"{t['key']}.h5")
        st.create_run("shear", "aqs", {})
        st.append_log("shear", {"strain": eps, "stress": eps**1.5})
        st.finish_run("shear", {})
        for j, (e, pj) in enumerate(((0.0, 0.650 + 0.002 * k), (0.02, 0.652 + 0.002 * k))):
            L = 6.0
            pk = Packing(rng.random((20, 2)) * L, np.ones(20), [L, L])
            st.create_run(f"dec_step{j}", "decompress", {"strain": e})
            st.finish_run(f"dec_step{j}", dict(phi_j=pj, strain=e, jammed_input=True, phi_j_lower=pj + 0.01),
                          snapshots={"jammed": pk})
        if k == 1:  # sample 1 unjammed at eps = 0.04
            st.create_run("dec_step2", "decompress", {"strain": 0.04})
            st.finish_run("dec_step2", dict(phi_j=float("nan"), strain=0.04, jammed_input=False, phi_j_lower=0.641))
    data = f4.collect(p, tmp_path)
    g = data[0.6]
    assert sorted(g["dec"]) == [0.0, 0.02] and all(len(d["phi_j"]) == 2 for d in g["dec"].values())
    assert g["lower"] == [(0.04, 0.641, f4.tasks_for(p)[1]["key"])]
    groups = {0.6: dict(eps_dec=np.array([0.0, 0.02]), phi_j=np.array([0.651, 0.653]),
                        phi_j_err=np.array([1e-3, 1e-3]), eps_lower=np.array([0.04]), phi_j_lower=np.array([0.641]),
                        lower_keys=["s1"]),
              0.62: dict(eps_dec=np.array([0.0, 0.02, 0.04]), phi_j=np.array([0.66, 0.661, 0.662]),
                         phi_j_err=np.array([np.nan, 1e-3, 1e-3]), eps_lower=np.array([0.02, 0.04]),
                         phi_j_lower=np.array([0.65, 0.655]), lower_keys=["s0", "s3"])}
    assert f4.lower_bound_rows(groups) == [dict(phi_g=0.6, strain=0.04, sample="s1", phi_j_lower=0.641),
                                           dict(phi_g=0.62, strain=0.02, sample="s0", phi_j_lower=0.65),
                                           dict(phi_g=0.62, strain=0.04, sample="s3", phi_j_lower=0.655)]
    fig, ax = plt.subplots()
    low = f4.plot_phi_j(ax, groups, p)
    assert [h.get_marker() for h in low] == ["^", "^"]
    assert np.allclose(np.concatenate([h.get_ydata() for h in low]), [0.641, 0.65, 0.655])
    labels = ax.get_legend_handles_labels()[1]
    assert sum("lower bound" in s for s in labels) == 1 and len(labels) == 3
    # no unjammed snapshot: no triangles
    assert f4.plot_phi_j(plt.subplots()[1], {0.6: {**groups[0.6], "eps_lower": np.array([]),
                                                   "phi_j_lower": np.array([])}}, p) == []
    plt.close("all")


def _peak_curve(e, nu=2.0, b=0.15, p=4):
    return 10.0 * e**nu * np.exp(-((e / b) ** p))


def test_fig3_eps_peak_and_claim():
    """fig3_yielding's table: eps_peak equals the peak fit where it works and falls back to the
    (labelled) raw maximum of the average curve where the peak window is too coarsely sampled;
    the verdict reads falling / flat trends off the table with their errors."""
    mod = load("fig3_yielding")
    p = mod.PRESETS["small"]
    rng = np.random.default_rng(0)
    fine = np.linspace(0, 0.3, 301)
    curves = [(fine, _peak_curve(fine) * (1 + 0.002 * rng.standard_normal(fine.size))) for _ in range(4)]
    r = mod.analyse_group(curves, p)
    e_true = 0.15 * (2 / 4) ** 0.25  # the maximum of the curve
    assert r["yield_method"] == "fit" and r["peak_method"] == "fit"
    assert r["eps_peak"] == r["eps_Y"] and abs(r["eps_Y"] - e_true) < 0.02
    coarse = np.linspace(0, 0.3, 31)  # ~4 points within 0.9 sigma_max: the fit refuses
    r = mod.analyse_group([(coarse, _peak_curve(coarse) * (1 + 0.01 * rng.standard_normal(31))) for _ in range(4)], p)
    assert r["yield_method"] == "none" and np.isnan(r["eps_Y"])
    assert r["peak_method"] == "raw max" and abs(r["eps_peak"] - e_true) <= 0.011
    rows = [dict(P0=0.01, phi_g=g, nu=2.0, nu_err=0.1, eps_Y=0.3 - 2 * g + 1.0, eps_Y_err=0.005,
                 sigma_Y=1 + 10 * g, sigma_Y_err=0.1, eps_peak=0.2, eps_peak_err=0.01, eps_b=0.2, eps_b_err=0.01)
            for g in (0.60, 0.62, 0.64)]
    v = mod.claim(rows)
    assert "eps_Y falls" in v and "nu is flat" in v and "eps_peak is flat" in v and "sigma_Y rises" in v
    assert "EFT comparison needs nu to vary" in v and "overshoot" not in v  # (no such column in these rows)
    v = mod.claim([dict(r, overshoot=1 + 5 * (r["phi_g"] - 0.6), overshoot_err=0.02) for r in rows])
    assert "overshoot rises with phi_g (slope 5 +- " in v
    # a value without an error (its resamples failed) is left out of the weighted slope, by name
    nan_err = [dict(r, eps_Y_err=math.nan) if r["phi_g"] == 0.64 else r for r in rows]
    v = mod.claim(nan_err)
    assert "eps_Y falls with phi_g" in v and "without phi_g = 0.64 (no error)" in v
    v = mod.claim([dict(r, eps_Y_err=math.nan) if r["phi_g"] > 0.6 else r for r in rows])
    assert "eps_Y not determined: values with errors at 1 phi_g" in v
    # the EFT line: the power-law EFT's eps_Y falls with nu at r = 0.97 (SM Sec. S2), and the
    # measured d ln eps_Y / d nu of points made from it (any scale) is the EFT's own
    nus = np.array([1.0, 1.5, 2.0])
    ey = 0.07 * mod.eft_eps_Y(nus)
    assert np.all(np.diff(ey) < 0)
    rows = [dict(r, nu=n, eps_Y=e) for r, n, e in zip(rows, nus, ey)]
    line = [x for x in mod.claim(rows).split("; ") if "d ln eps_Y" in x][0]
    measured, pred = float(line.split("measured ")[1].split(" ")[0]), float(line.split("0.97) ")[1].split(" ")[0])
    assert pred < 0 and measured == pytest.approx(pred, rel=0.1)


def test_fig3_analyse_finished_refuses_a_folder_without_a_run(tmp_path, capsys):
    """--analyse-finished runs nothing: on a folder that is not a run of this scene it stops with
    a message naming it and writes nothing there."""
    mod = load("fig3_yielding")
    with pytest.raises(SystemExit, match="not a run folder"):
        mod.main(["--preset", "small", "--out", str(tmp_path / "none"), "--analyse-finished"])
    assert not (tmp_path / "none").exists()
    (tmp_path / "run").mkdir()
    mod.main(["--preset", "small", "--out", str(tmp_path / "run"), "--estimate-only"])
    from granshear.workflow import prepare_out, resolve_params, scene_parser

    p, _ = resolve_params(scene_parser("", mod.PRESETS, "x"), mod.PRESETS, ["--preset", "small"])
    prepare_out(tmp_path / "run", p)
    with pytest.raises(SystemExit, match="no finished sample"):
        mod.main(["--preset", "small", "--out", str(tmp_path / "run"), "--analyse-finished"])


def test_fig3_prepare_only_makes_the_preparations_the_run_then_reuses(tmp_path):
    """--prepare-only runs the swap-MC preparations of the unfinished samples and nothing else;
    the run afterwards copies them into its samples instead of repeating the chain."""
    from granshear.store import Store

    mod = load("fig3_yielding")
    args = ["--preset", "small", "--serial", "--out", str(tmp_path / "run"), "--set", "n=32", "--set", "sweeps=300",
            "--set", "phi_g=[0.5]", "--set", "samples=1", "--set", "max_strain=0.02", "--set", "step=2e-3",
            "--set", "eps_min=0.004"]
    assert mod.main(args + ["--prepare-only"]) == 0
    prep = tmp_path / "run" / "prep" / "prep_phig0.5_s0.h5"
    assert Store(prep, create=False).run_attrs("sample")["complete"]
    assert not list((tmp_path / "run").glob("samples/*.h5"))
    t_prep = Store(prep, create=False).run_attrs("swapmc")["provenance"]["time"]
    with pytest.raises(SystemExit, match="exclude each other"):
        mod.main(args + ["--prepare-only", "--analyse-finished"])
    # --only without --prepare-only: the matching samples alone, then the analysis of all finished
    with pytest.raises(SystemExit, match="matches no sample"):
        mod.main(args + ["--only", "P3_*"])
    mod.main(args + ["--only", "P10_*"])
    assert sorted(x.name for x in (tmp_path / "run").glob("samples/*.h5")) == ["P10_phig0.5_s0.h5"]
    assert [r["p0"] for r in csv.DictReader(open(tmp_path / "run" / "table.csv"))] == ["10.0"]
    mod.main(args)
    for p0 in ("0.01", "10"):
        st = Store(tmp_path / "run" / "samples" / f"P{p0}_phig0.5_s0.h5", create=False)
        a = st.run_attrs("swapmc")
        assert a["copied_from"] == str(prep) and a["provenance"]["time"] == t_prep and st.run_attrs("sample")["complete"]
    # the report's cost section counts the one preparation the two samples share once
    report = (tmp_path / "run" / "report.md").read_text()
    assert "## Cost" in report and "The 2 samples and their 1 preparations took" in report


def test_fig3_pressure_columns():
    """fig3_yielding's pressure columns: P at the largest strain (mean, SEM), the samples that
    unjam (P < 1e-8) and the medians of their unjamming / re-jamming strains, read off the
    curves; a sample that never unjams counts in P_end only."""
    from granshear.analysis import P_UNJAM, jamming_transitions

    mod = load("fig3_yielding")
    e = np.linspace(0, 0.01, 11)
    jammed = 1e-2 * (1 + 100 * e)                        # P rises under shear, never unjams
    unjam = np.where((e > 0.0015) & (e < 0.0055), 1e-12, jammed)   # unjams at 0.002, re-jams at 0.006
    late = np.where(e > 0.0075, 1e-12, jammed)             # unjams at 0.008, never re-jams
    assert jamming_transitions(e, unjam) == pytest.approx((0.002, 0.006))
    assert np.isnan(jamming_transitions(e, late)[1]) and np.isnan(jamming_transitions(e, jammed)[0])
    # the start state is not an unjamming, however low its P
    assert np.isnan(jamming_transitions(e, np.r_[1e-12, jammed[1:]])[0])
    r = mod.pressure_columns([(e, 0 * e, jammed), (e, 0 * e, unjam), (e, 0 * e, late)])
    ends = np.array([jammed[-1], unjam[-1], late[-1]])
    assert r["P_end"] == pytest.approx(ends.mean()) and r["P_end_err"] == pytest.approx(ends.std(ddof=1) / np.sqrt(3))
    assert r["n_unjammed"] == 2 and r["unjam_eps"] == pytest.approx(0.005) and r["rejam_eps"] == pytest.approx(0.006)
    assert set(mod.PRESSURE_COLUMNS) == set(r)
    with pytest.raises(ValueError, match="p_unjam"):
        jamming_transitions(e, jammed, p_unjam=-P_UNJAM)
    with pytest.raises(ValueError, match="one length"):
        jamming_transitions(e, jammed[:-1])


def test_fig3_summary_formatting():
    """The README table's numbers: value and error to the error's second significant digit."""
    mod = load("fig3_yielding")
    assert mod.pm(0.12437, 0.00182) == "0.1244 ± 0.0018"
    assert mod.pm(14.5834, 0.0752) == "14.583 ± 0.075" and mod.pm(2.0, 1.5) == "2.0 ± 1.5"
    assert mod.pm(math.nan, 0.1) == "–" and mod.pm(0.12272, math.nan) == "0.123"


def test_fig3_nu_window_scan_sees_a_late_rejamming():
    """nu against the start of the fit window: on power-law curves sigma = a eps^nu (up to a drop
    at eps = 0.25) every window gives nu; when one curve of three is zero (unjammed) until
    eps = 0.02 and then rises as (eps - 0.02)^nu, the paper's window from 0.01 is biased up by
    that rise (the offset raises the log-slope by eps / (eps - 0.02)) and the bias falls as the
    window opens later."""
    mod = load("fig3_yielding")
    p = dict(mod.PRESETS["small"], eps_min=0.01, x=0.9, c=0.98)
    e = np.linspace(0, 0.3, 601)
    peak = np.where(e <= 0.25, 1.0, np.clip(1 - 20 * (e - 0.25), 0.2, 1))   # pure power law, then a drop
    rng = np.random.default_rng(1)
    pure = [(e, 3.0 * e**1.8 * peak * (1 + 0.001 * rng.standard_normal(e.size))) for _ in range(3)]
    r = mod.nu_window_scan(pure, p)
    for em in mod.NU_WINDOW_STARTS:
        assert r[f"nu_from{em:g}"] == pytest.approx(1.8, abs=0.05)
    late = [pure[0], pure[1], (e, 3.0 * np.clip(e - 0.02, 0, None) ** 1.8 * peak)]
    early = mod.analyse_group(late, p)["nu"]
    r = mod.nu_window_scan(late, p)
    biased = [early] + [r[f"nu_from{em:g}"] for em in mod.NU_WINDOW_STARTS]
    assert early > 1.8 + 0.1 and all(b > 1.8 for b in biased) and np.all(np.diff(biased) < 0)


def test_fig3_paper_claims_read_off_the_table():
    """fig3_yielding.paper_claims: each of the paper's claims is read at 2 sigma — a clear trend
    in the claimed direction holds, the opposite one does not, a wide one is not resolved; nu > 1
    near jamming per phi_g, named where it is not resolved; hardening at the smallest phi_g
    refutes "it disappears for poorly annealed states"; a falling eps_Y over-compressed refutes
    "it does not fall"."""
    mod = load("fig3_yielding")
    rows = []
    for g in (0.60, 0.62, 0.64):
        rows.append(dict(P0=0.01, phi_g=g, nu=2.0 + 50 * (g - 0.6), nu_err=0.1 if g > 0.6 else 0.8,
                         **{"nu_from0.03": 1.8, "nu_from0.03_err": 0.1}, eps_Y=0.3 - 2 * (g - 0.6), eps_Y_err=0.005,
                         eps_b=0.2, eps_b_err=0.05, sigma_Y=1 + 10 * g, sigma_Y_err=0.1))
        rows.append(dict(P0=10.0, phi_g=g, nu=0.8, nu_err=0.1, **{"nu_from0.03": 0.8, "nu_from0.03_err": 0.1},
                         eps_Y=0.2 - 3 * (g - 0.6), eps_Y_err=0.005, eps_b=0.2, eps_b_err=0.01,
                         sigma_Y=3 + 20 * g, sigma_Y_err=0.1))
    got = {(c["claim"], c["P0"]): c for c in mod.paper_claims(rows)}

    def verdict(start, p0=0.01, exact=False):
        (c,) = [v for (k, p), v in got.items() if (k == start if exact else k.startswith(start)) and p == p0]
        return c["verdict"], c["z"]

    assert verdict("near jamming the packings shear-harden")[0] == "holds at phi_g = 0.62, 0.64; not resolved at phi_g = 0.6"
    assert verdict("over-compressed they do not", 10.0)[0] == "holds"
    v, z = verdict("near jamming eps_Y falls with phi_g (Fig. 3A, C)")
    assert v == "holds" and z < -2
    assert verdict("near jamming eps_Y falls with phi_g, read by")[0] == "not resolved"   # flat eps_b
    assert verdict("near jamming nu rises with phi_g (Fig. 3B)")[0] == "holds"
    assert verdict("sigma_Y rises")[0] == "holds"
    assert verdict("over-compressed eps_Y does not fall", 10.0)[0] == "does not hold"
    assert verdict("near jamming hardening disappears for poorly annealed states: nu ~ 1 at the smallest phi_g "
                   "(Fig. 3A), fit window")[0] == "does not hold"                       # 1.8 +- 0.1 at 0.60
    assert verdict("near jamming hardening disappears for poorly annealed states: nu ~ 1 at the smallest phi_g "
                   "(Fig. 3A)", exact=True)[0] == "not resolved"                       # 2.0 +- 0.8: too wide
    v, z = verdict("eps_Y falls as nu grows")
    assert v == "holds" and z < -2   # (eps_Y falls while nu rises)
    flat = [dict(r, eps_Y=0.2, eps_Y_err=0.05) if r["P0"] == 0.01 else r for r in rows]
    assert {c["verdict"] for c in mod.paper_claims(flat) if c["claim"].startswith("near jamming eps_Y falls with phi_g (")} \
        == {"not resolved"}


def _fig4_data(rng):
    """collect()-shaped data: 2 phi_g x 4 samples, each decompressed at 6 strains (2D Poisson
    packings as the jammed states), one snapshot already unjammed."""
    eps = np.linspace(0, 0.1, 51)
    data = {}
    for pg, nu, k in ((0.60, 1.5, 0.3), (0.62, 2.0, 0.2)):
        g = data[pg] = dict(curves=[], dec={}, lower=[])
        for s in range(4):
            g["curves"].append((eps, eps**nu * (1 + 0.05 * rng.standard_normal() + 0.01 * rng.standard_normal(51))))
            for e in (0.0, 0.02, 0.04, 0.06, 0.08, 0.1):
                if s == 3 and e == 0.06:
                    g["lower"].append((e, 0.4, f"phig{pg:g}_s3"))
                    continue
                phi = 0.55 - k * e + 0.003 * rng.standard_normal()
                L = np.sqrt(120 * np.pi / 4 / phi)
                from granshear.packing import Packing

                d = g["dec"].setdefault(e, dict(phi_j=[], packings=[], samples=[]))
                d["phi_j"].append(phi)
                d["packings"].append(Packing(rng.random((120, 2)) * L, np.ones(120), [L, L]))
                d["samples"].append(s)
    return data


def test_fig4_outputs_carry_the_bootstrap_and_both_phi_r(tmp_path, monkeypatch):
    """fig4 main on collected data (no simulation): the per-point phi_j and dv2 are the old ones
    (mean over the jammed samples; VolumeFluctuation of their packings), table.csv and
    summary.json carry the bootstrap errors, and phi_r_measured adds the *_meas columns and a
    second bootstrap row per phi_g; without it the report says so."""
    import csv
    import json

    import granshear.ensemble
    from granshear.analysis import VolumeFluctuation

    f4 = load("fig4_entropy")
    data = _fig4_data(np.random.default_rng(0))
    monkeypatch.setattr(f4, "collect", lambda p, out, tasks=None: data)
    monkeypatch.setattr(granshear.ensemble, "run_ensemble", lambda *a, **k: None)
    base = ["--serial", "--set", "ns=[2,4,6,8,10,12]", "--set", "n_fit_min=6", "--set", "phi_r=0.55",
            "--set", "n_boot=10", "--set", "phi_g=[0.6,0.62]", "--set", "samples=4"]
    for meas in (False, True):
        out = tmp_path / f"run{meas}"
        assert f4.main(base + ["--out", str(out)] + (["--set", "phi_r_measured=[0.54,0.545]"] if meas else [])) == 0
        with open(out / "table.csv") as fh:
            rows = list(csv.DictReader(fh))
        head = set(rows[0])
        assert {"xi_Ed_boot_err", "xi_Ed_p16", "xi_Ed_p84", "nu_boot_err", "dxi_boot_err", "boot_fail_fraction"} <= head
        assert ({"phi_r_meas", "xi_Ed_meas", "xi_Ed_meas_boot_err", "boot_fail_fraction_meas"} <= head) == meas
        assert all(float(r["xi_Ed_boot_err"]) > 0 for r in rows)
        summ = json.loads((out / "summary.json").read_text())
        boot = summ["bootstrap"]
        assert boot["n_boot"] == 10 and boot["phi_r"] == ([0.55, 0.5425] if meas else [0.55])
        assert len(boot["rows"]) == (4 if meas else 2) and all(isinstance(b["failures"], dict) for b in boot["rows"])
        report = (out / "report.md").read_text()
        assert ("phi_r_measured not given" in report) != meas and "bootstrap over samples" in report
        for pt in summ["points"]:
            d = data[pt["phi_g"]]["dec"][pt["strain"]]
            assert pt["phi_j"] == pytest.approx(np.mean(d["phi_j"]), rel=1e-14) and pt["n_jammed"] == len(d["phi_j"])
            assert pt["phi_j_boot_err"] > 0 and ("delta_s_meas_boot_err" in pt) == meas
        pt = summ["points"][3]
        vf = VolumeFluctuation([2, 4, 6, 8, 10, 12], n_fit_min=6)
        for i, pk in enumerate(data[pt["phi_g"]]["dec"][pt["strain"]]["packings"]):
            vf.compute(pk, reset=i == 0)
        assert pt["dv2"] == pytest.approx(vf.dv2, rel=1e-12) and pt["dv2_err"] == pytest.approx(vf.dv2_err, rel=1e-12)


def test_fig4_analyse_finished_reads_only_finished_samples(tmp_path, monkeypatch):
    """fig4 --analyse-finished runs nothing and analyses the samples whose run 'fig4' is complete
    (the others, unfinished or absent, are left out and counted); a folder without params.json,
    or without any finished sample, is refused naming the option."""
    import granshear.ensemble
    from granshear.store import Store

    f4 = load("fig4_entropy")
    data = _fig4_data(np.random.default_rng(0))
    seen = {}
    monkeypatch.setattr(f4, "collect", lambda p, out, tasks=None: seen.setdefault("tasks", tasks) and data)
    base = ["--serial", "--set", "ns=[2,4,6,8,10,12]", "--set", "n_fit_min=6", "--set", "phi_r=0.55",
            "--set", "n_boot=10", "--set", "phi_g=[0.6,0.62]", "--set", "samples=2"]
    with pytest.raises(SystemExit, match="--analyse-finished: .* not a run folder"):
        f4.main(base + ["--out", str(tmp_path / "none"), "--analyse-finished"])
    out = tmp_path / "run"
    monkeypatch.setattr(granshear.ensemble, "run_ensemble", lambda *a, **k: None)
    assert f4.main(base + ["--out", str(out)]) == 0  # (the folder's params.json; nothing run)
    with pytest.raises(SystemExit, match="no finished sample"):
        f4.main(base + ["--out", str(out), "--analyse-finished"])

    def no_run(*a, **k):
        raise AssertionError("--analyse-finished ran samples")

    monkeypatch.setattr(granshear.ensemble, "run_ensemble", no_run)
    from granshear.workflow import resolve_params, scene_parser

    keys = [t["key"] for t in f4.tasks_for(resolve_params(scene_parser(f4.__doc__, f4.PRESETS, "x"), f4.PRESETS,
                                                              base)[0])]
    for k, finish in zip(keys, (True, False, True)):  # (the 4th store is absent)
        st = Store(out / "samples" / f"{k}.h5")
        st.create_run("fig4", "fig4", {})
        if finish:
            st.finish_run("fig4", {})
    seen.clear()
    assert f4.main(base + ["--out", str(out), "--analyse-finished"]) == 0
    assert [t["key"] for t in seen["tasks"]] == [keys[0], keys[2]] and len(keys) == 4


def test_fig4_central_decompresses_the_snapshots_of_a_fig3_run(tmp_path):
    """fig4's source mode (preset central): the finished near-jamming samples of a fig3 run with
    snapshots become its tasks (random starts included, P0 = 10 left out), each copied in and its
    snapshots decompressed there; the fig3 run's stores are not changed; collect groups them by
    phi_g (random starts: None, first in the tables, "none" in the CSV). N = 32 (seconds)."""
    import numpy as np

    from granshear.store import Store

    f3, f4 = load("fig3_yielding"), load("fig4_entropy")
    run = tmp_path / "fig3"
    groups = ('groups=[{phi_g=[0.5], p0=[0.01], seeds=[1, 2], max_strain=0.02, snapshot_strains=[0.0, 0.02], '
              'shared_jamming=true}, {phi_g="none", p0=[0.01], seeds=[0, 1], max_strain=0.02, '
              'snapshot_strains=[0.0, 0.02], shared_jamming=true}]')
    assert f3.main(["--preset", "deep", "--serial", "--out", str(run), "--set", "n=32", "--set", "sweeps=300",
                    "--set", "min_tau=none", "--set", "phi_g=[0.5]", "--set", "samples=1", "--set", "p0=[0.01, 10.0]",
                    "--set", "max_strain=0.02", "--set", "step=2e-3", "--set", "eps_min=0.004", "--set",
                    "dphi0=1e-3", "--set", "dphi_min=1e-5", "--set", groups]) == 0
    before = {q.name: q.read_bytes() for q in (run / "samples").glob("*.h5")}
    p = dict(f4.PRESETS["central"], preset="central", source=str(run), dec_steps=[2e-3, 5e-4, 1e-4, 2e-5])
    assert p["unjammed"] == "compress"
    tasks = f4.tasks_for(p)
    assert [t["key"] for t in tasks] == ["P0.01_phig0.5_s1", "P0.01_random_s0"]
    assert [t["phi_g"] for t in tasks] == [0.5, None] and all(t["snapshot_strains"] == [0.0, 0.02] for t in tasks)
    out = tmp_path / "fig4" / "samples"
    out.mkdir(parents=True)
    for t in tasks:
        summ = f4.fig4_task(t, out / f"{t['key']}.h5")
        assert summ["n_decompressions"] == 2
        st = Store(out / f"{t['key']}.h5", create=False)
        decs = sorted(r for r in st.runs() if r.startswith("dec_"))
        assert len(decs) == 2 and all(st.run_attrs(r)["complete"] for r in decs)
    assert {q.name: q.read_bytes() for q in (run / "samples").glob("*.h5")} == before
    data = f4.collect(p, tmp_path / "fig4")
    assert [k for k, _ in f4.by_phi_g(data)] == [None, 0.5]
    for k in (None, 0.5):
        assert len(data[k]["curves"]) == 1
        got = sorted(data[k]["dec"]) + sorted(x[0] for x in data[k]["lower"])
        assert np.allclose(sorted(got), [0.0, 0.02])
    # unjammed = 'compress': every snapshot that was already unjammed has its phi_j from below (a
    # jamming search from it), above its phi; beside_rows counts them per (phi_g, strain)
    for t in tasks:
        st = Store(out / f"{t['key']}.h5", create=False)
        for r in (r for r in st.runs() if r.startswith("dec_")):
            res = st.run_attrs(r)["result"]
            cmp = "cmp_" + r[4:]
            assert st.has_run(cmp) == (not np.isfinite(res["phi_j"]))
            if st.has_run(cmp):
                assert st.run_attrs(cmp)["result"]["phi_j"] > res["phi_j_lower"]
    beside = f4.beside_rows(data)
    n_low = sum(len(g["lower"]) for g in data.values())
    assert sum(b["n_lower"] for b in beside) == sum(b["n_compressed"] for b in beside) == n_low
    print(f"(fig4 central test: {n_low} unjammed snapshots compressed)")
    f4.write_csv(tmp_path / "t.csv", [dict(phi_g=None, x=1), dict(phi_g=0.5, x=2)])
    assert (tmp_path / "t.csv").read_text().split() == ["phi_g,x", "none,1", "0.5,2"]
    with pytest.raises(SystemExit, match="not a run folder"):
        f4.tasks_for(dict(p, source=str(tmp_path / "nowhere")))


def test_fig4_points_beside_the_decompressions():
    """fig4's table_points: the compressed unjammed snapshots (beside_rows) joined onto the
    decompression points by (phi_g, strain), a strain without any jammed decompression a row of
    its own (n_jammed 0); a run whose every snapshot unjammed has no Edwards chain and says so."""
    f4 = load("fig4_entropy")
    data = {None: dict(curves=[], dec={}, lower=[(0.02, 0.6539, "a"), (0.02, 0.6539, "b"), (0.04, 0.6539, "a")],
                       cmp={0.02: [0.6550, 0.6560], 0.04: [0.6571]}),
            0.6: dict(curves=[], dec={}, lower=[], cmp={})}
    beside = f4.beside_rows(data)
    assert [(b["phi_g"], b["strain"], b["n_lower"], b["n_compressed"]) for b in beside] == [(None, 0.02, 2, 2),
                                                                                          (None, 0.04, 1, 1)]
    assert beside[0]["phi_j_cmp"] == pytest.approx(0.6555) and beside[0]["phi_j_cmp_err"] == pytest.approx(0.0005)
    assert math.isnan(beside[1]["phi_j_cmp_err"])
    pts = [dict(phi_g=None, strain=0.02, samples=2, n_jammed=1, phi_j=0.66, phi_j_err=1e-3)]
    got = f4.merge_points(pts, beside)
    assert [(r["strain"], r["n_jammed"], r["n_compressed"]) for r in got] == [(0.02, 1, 2), (0.04, 0, 1)]
    assert got[0]["phi_j"] == 0.66 and math.isnan(got[1]["phi_j"]) and got[1]["phi_j_cmp"] == pytest.approx(0.6571)
    with pytest.raises(ValueError, match="no group has a jammed decompression"):
        f4.analyse(data, dict(f4.PRESETS["small"], preset="small"))
    # the scene then writes what it has: the points beside, Fig. 4A, a summary that says so
    out = Path(tempfile.mkdtemp())
    assert f4.beside_only(data, beside, dict(f4.PRESETS["central"]), out) == 0
    rows = list(csv.DictReader(open(out / "table_points.csv")))
    assert [(r["phi_g"], r["strain"], r["n_compressed"]) for r in rows] == [("none", "0.02", "2"), ("none", "0.04", "1")]
    assert "no jammed snapshot" in json.loads((out / "summary.json").read_text())["message"]
    assert (out / "fig4a_phij_vs_strain.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="parameter unjammed must be one of"):
        f4.main(["--preset", "small", "--set", "unjammed='drop'", "--estimate-only"])


def test_fig4_analysis_parameters_may_change_under_the_same_out(tmp_path):
    """fig4's ANALYSIS_KEYS (cluster sizes, fit windows, references, bootstrap) are read by the
    analysis only: a run folder takes other values (params.json records them, analysis_changes);
    a parameter of the stored runs (dec_steps) is still refused; the central preset's clusters stay
    below N/2 - 100 (n = 500 of 1000 reaches periodic images in sheared states)."""
    import json

    from granshear.workflow import prepare_out

    f4 = load("fig4_entropy")
    p = dict(f4.PRESETS["small"], preset="small")
    out = tmp_path / "run"
    prepare_out(out, p, analysis_keys=f4.ANALYSIS_KEYS)
    (out / "result.txt").write_text("a result")
    prepare_out(out, dict(p, ns=[2, 4, 6], n_boot=50), analysis_keys=f4.ANALYSIS_KEYS)
    (change,) = json.loads((out / "params.json").read_text())["analysis_changes"]
    assert change["ns"] == [p["ns"], [2, 4, 6]] and change["n_boot"] == [p["n_boot"], 50]
    with pytest.raises(SystemExit, match="other parameters"):
        prepare_out(out, dict(p, ns=[2, 4, 6], n_boot=50, dec_steps=[1e-3]), analysis_keys=f4.ANALYSIS_KEYS)
    with pytest.raises(SystemExit, match="other parameters"):  # (a scene that names none: as before)
        prepare_out(out, dict(p, ns=[2, 4]))
    assert max(f4.PRESETS["central"]["ns"]) <= f4.PRESETS["central"]["n"] / 2 - 100
