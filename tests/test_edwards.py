"""Edwards entropy (compactivity integral, master curve), the s = s* + c sigma^xi fit, the
configurational-entropy route from CSV tables, and the ensemble table joined with theory."""
import csv

import numpy as np
import pytest
from scipy.integrate import quad

from granshear.analysis import (PAPER_DV2_COEFFICIENTS, fit_nonlinear_exponent, ConfigurationalEntropyRoute, EdwardsEntropy,
                                NotComputedError, eft_breaking_point, ensemble_table, entropy_vs_stress,
                                fit_power_law_offset, group_runs, read_table, xi_holographic)
from granshear.packing import Packing
from granshear.store import Store


def paper_dv2(u):
    c0, c1, c2 = PAPER_DV2_COEFFICIENTS
    return c0 + c1 * u + c2 * u * u


def test_compactivity_and_entropy_match_the_paper_integrals():
    """1/chi = int dphi/(phi^2 dv2), Delta s = -int dphi/(phi^2 chi), nested quad vs the code."""
    ed = EdwardsEntropy(phi_r=0.655).set_master_curve(PAPER_DV2_COEFFICIENTS)
    phi = np.array([0.655, 0.66, 0.665, 0.675])
    inv = [quad(lambda u: 1 / (u * u * paper_dv2(u)), 0.655, p)[0] for p in phi]
    ds = [-quad(lambda v: quad(lambda u: 1 / (u * u * paper_dv2(u)), 0.655, v)[0] / v**2, 0.655, p)[0] for p in phi]
    np.testing.assert_allclose(ed.inverse_compactivity(phi), inv, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ed.delta_s(phi), ds, rtol=1e-9, atol=1e-14)
    assert ed.delta_s(0.655) == 0 and np.isinf(ed.compactivity(0.655))
    assert np.all(ed.delta_s(phi[1:]) < 0)  # fewer packings above phi_r


def test_constant_dv2_closed_form():
    c, pr = 0.02, 0.6
    ed = EdwardsEntropy(phi_r=pr).set_master_curve([c])
    p = np.array([0.61, 0.63])
    np.testing.assert_allclose(ed.inverse_compactivity(p), (1 / pr - 1 / p) / c, rtol=1e-12)
    exact = -((1 / (2 * pr**2) - 1 / (2 * p**2)) - (1 / p) * (1 / pr - 1 / p)) / c
    np.testing.assert_allclose(ed.delta_s(p), exact, rtol=1e-12)


def test_master_curve_fit_and_error_propagation():
    """Noisy dv2 points around the paper's quadratic: coefficients within 3 sigma; the Monte-Carlo
    error of Delta s grows away from phi_r."""
    rng = np.random.default_rng(0)
    pj = np.linspace(0.655, 0.69, 25)
    err = 0.02 * paper_dv2(pj)
    ed = EdwardsEntropy().compute(pj, paper_dv2(pj) + rng.normal(0, err), err)
    np.testing.assert_allclose(ed.dv2(pj), paper_dv2(pj), rtol=0.05)
    z = (ed.coefficients - PAPER_DV2_COEFFICIENTS) / np.sqrt(np.diag(ed.covariance))
    assert np.all(np.abs(z) < 3)
    e = ed.delta_s_err(np.array([0.66, 0.68]))
    assert 0 < e[0] < e[1]
    with pytest.raises(ValueError, match="degree"):
        EdwardsEntropy(degree=2).compute(pj[:3], paper_dv2(pj[:3]))
    with pytest.raises(ValueError, match="phi_r"):
        EdwardsEntropy(phi_r=1.2)
    with pytest.raises(ValueError, match="not positive"):
        EdwardsEntropy(phi_r=0.6).set_master_curve([-1.0, 1.0]).delta_s(0.9)
    with pytest.raises(NotComputedError):
        EdwardsEntropy().coefficients


def test_power_law_offset_recovers_xi_at_stated_rate():
    """s = s* + c sigma^xi with noise: xi within 1 error in ~68 %, within 2 in >= 90 % of 100 fits."""
    rng = np.random.default_rng(1)
    sg = np.linspace(1e-3, 2e-2, 30)
    z = []
    for _ in range(100):
        f = fit_power_law_offset(sg, -2 + 5 * sg**0.6 + rng.normal(0, 0.005, sg.size))
        z.append((f.xi - 0.6) / f.xi_err)
    z = np.abs(z)
    assert 0.55 < np.mean(z < 1) < 0.82 and np.mean(z < 2) >= 0.9
    f = fit_power_law_offset(sg, -2 + 5 * sg**0.6)
    assert f.xi == pytest.approx(0.6, abs=1e-6) and f.s_star == pytest.approx(-2, abs=1e-6)
    with pytest.raises(ValueError, match="at least 4"):
        fit_power_law_offset(sg[:3], sg[:3])


def test_entropy_vs_stress_mapping():
    e_phi = np.array([0.0, 0.02, 0.04, 0.2])
    sig, s, err = entropy_vs_stress(e_phi, [0.66, 0.65, 0.64, 0.6], np.linspace(0, 0.1, 11),
                                    np.linspace(0, 0.1, 11) ** 2, lambda p: 10 * p)
    np.testing.assert_allclose(sig, [0, 4e-4, 16e-4])  # eps = 0.2 outside the stress curve
    np.testing.assert_allclose(s, [6.6, 6.5, 6.4])
    assert err is None


def test_configurational_entropy_route_from_csv(tmp_path):
    """Tables built so that s_conf(sigma) = 2 + 2 sigma^0.5 exactly: the route recovers xi = 0.5."""
    pg = np.linspace(0.58, 0.66, 41)
    pj_of_pg = 0.64 + 0.5 * (pg - 0.58)            # increasing
    sc_of_pg = 3.0 - 20 * (pg - 0.58)               # decreasing with annealing
    f1, f2 = tmp_path / "sconf.csv", tmp_path / "phij.csv"
    with open(f1, "w", newline="") as fh:
        fh.write("# s_conf(phi_g): synthetic test table\n")
        w = csv.writer(fh); w.writerow(["phi_g", "s_conf"]); w.writerows(zip(pg, sc_of_pg))
    with open(f2, "w", newline="") as fh:
        w = csv.writer(fh); w.writerow(["phi_g", "phi_j"]); w.writerows(zip(pg, pj_of_pg))
    eps = np.linspace(0.005, 0.1, 20)
    sigma_eps = 0.5 * eps**1.5
    # choose phi_j(eps) so that s_conf = 2 + 2 sigma^0.5 (linear interpolation exact: tables linear)
    target = 2 + 2 * sigma_eps**0.5
    pg_needed = 0.58 + (3.0 - target) / 20
    pj_eps = 0.64 + 0.5 * (pg_needed - 0.58)
    r = ConfigurationalEntropyRoute(f1, f2).compute(eps, pj_eps, eps, sigma_eps)
    assert r.n_dropped == 0
    assert r.xi == pytest.approx(0.5, abs=1e-5) and r.fit.s_star == pytest.approx(2.0, abs=1e-4)
    bad = tmp_path / "bad.csv"
    bad.write_text("phi_g,s\n0.6,1\n")
    with pytest.raises(ValueError, match="s_conf"):
        ConfigurationalEntropyRoute(bad, f2)
    with pytest.raises(ValueError, match="increase"):
        ConfigurationalEntropyRoute(f1, {"phi_g": [0.6, 0.62], "phi_j": [0.66, 0.65]})
    assert read_table({"phi_g": [1], "phi_j": [2]}, ("phi_g", "phi_j"))["phi_j"][0] == 2


# ---------------------------------------------------------------- the stored ensemble
def _synthetic_store(path, rng):
    """Two groups x 4 samples of synthetic AQS curves (known nu), and for each group 5 decompression
    runs whose 'jammed' packings are ideal-gas-like (Poisson, equal disks) at phi_j(eps)."""
    st = Store(path)
    eps = np.arange(0, 301) * 1e-3
    truth = {}
    for g, nu, b in (("g0.60", 1.5, 0.17), ("g0.64", 2.2, 0.13)):
        clean = eps**nu * np.exp(-(eps / b) ** 6)
        # the exponent the window fit gives on the noiseless curve (the peak factor bends it slightly)
        truth[g] = (nu, fit_nonlinear_exponent(eps[1:], clean[1:]).nu)
        for k in range(4):
            s = clean * np.exp(rng.normal(0, 0.01, eps.size))
            name = f"{g}_s{k}"
            st.create_run(name, "aqs", {"phi_g": float(g[1:]), "step": 1e-3})
            st.append_log(name, {"strain": eps, "stress": s})
            st.finish_run(name, {"n_steps": eps.size})
        for j, e in enumerate((0.0, 0.02, 0.04, 0.06, 0.08)):
            phi = 0.46 - (0.4 if g == "g0.60" else 0.3) * e
            n = 300
            L = np.sqrt(n * np.pi / 4 / phi)
            p = Packing(rng.random((n, 2)) * L, np.ones(n), [L, L], tilt=[e * L, 0, 0])
            name = f"{g}_s0_dec{j}"
            st.create_run(name, "decompress", {"strain": e})
            st.finish_run(name, {"phi_j": p.phi}, snapshots={"jammed": p})
    return st, truth


def test_ensemble_table_with_theory(tmp_path):
    rng = np.random.default_rng(3)
    st, truth = _synthetic_store(tmp_path / "ens.h5", rng)
    gr = group_runs(st)
    assert sorted(gr) == ["g0.60", "g0.64"] and len(gr["g0.60"]["aqs"]) == 4 and len(gr["g0.64"]["decompress"]) == 5
    t = ensemble_table(st, phi_r=0.40, ns=[8, 12, 16, 24, 32, 40], n_ref=300, degree=6,
                       csv_path=tmp_path / "table.csv", png_path=tmp_path / "table.png")
    for row in t.rows:
        nu, nu_window = truth[row["group"]]
        assert row["n_samples"] == 4 and row["n_phi_j"] == 5 and row["error_method"] == "bootstrap"
        assert abs(nu_window - nu) < 0.06
        assert abs(row["nu"] - nu_window) < 3 * row["nu_err"]
        assert 0 < row["eps_Y"] < row["eps_b_mean"] + 0.05 and row["eps_Y_err"] > 0
        assert row["xi_holo"] == pytest.approx(2 / (3 + nu**2 / 3), abs=0.05)
        assert row["xi_holo_err"] > 0
        eft = eft_breaking_point(row["nu"], 0.97)
        assert row["eft_eps_Y"] == pytest.approx(eft["eps_Y"])
        assert np.isfinite(row["xi_Ed"]) and row["xi_Ed_err"] > 0
        assert row["phi_g"] == pytest.approx(float(row["group"][1:]))
    # EFT trend over the two nu: sigma_Y/G0 increases with nu
    r0, r1 = sorted(t.rows, key=lambda r: r["nu"])
    assert r1["eft_sigma_Y_over_G0"] > r0["eft_sigma_Y_over_G0"]
    lines = (tmp_path / "table.csv").read_text().splitlines()
    assert lines[0].startswith("group,phi_g,n_samples,nu,nu_err") and len(lines) == 3
    assert (tmp_path / "table.png").stat().st_size > 5000
    assert np.allclose(xi_holographic([0, 3]), [2 / 3, 2 / 6])


def test_cli_analyse(tmp_path, capsys):
    import json

    from granshear.cli import main

    st, truth = _synthetic_store(tmp_path / "cli.h5", np.random.default_rng(4))
    src = [f"{st.path}:g0.64_s{k}" for k in range(4)]
    assert main(["analyse", "fit", *src]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["nu"] - truth["g0.64"][1]) < 0.05 and out["n_curves"] == 4
    assert main(["analyse", "yield", *src, "--c", "0.9", "--degree", "6"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.05 < out["eps_Y"] < 0.15 and "eps_b_mean" in out
    assert main(["analyse", "voronoi", f"{st.path}:g0.60_s0_dec2/jammed", "--out", str(tmp_path / "v.csv")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["sum_error"]) < 1e-9 and (tmp_path / "v.csv").read_text().startswith("index,diameter,volume")
    assert main(["analyse", "fit", f"{st.path}"]) == 2  # clear error, no traceback
    assert "STORE.h5:RUN" in capsys.readouterr().err


# ---------------------------------------------------------------- the table is GroupAnalysis per group
_GROUP_COLUMNS = (("nu", "nu"), ("nu_err", "nu_err"), ("eps_Y", "eps_Y"), ("eps_Y_err", "eps_Y_err"),
                  ("sigma_Y", "sigma_Y"), ("sigma_Y_err", "sigma_Y_err"), ("eps_b_mean", "eps_b"),
                  ("eps_b_sem", "eps_b_err"), ("n_samples", "n_samples"))


@pytest.mark.parametrize("error", ["bootstrap", "jackknife"])
def test_ensemble_table_equals_group_analysis(tmp_path, error):
    """ensemble_table's per-group numbers are GroupAnalysis' for the same curves, for both error
    methods (bootstrap the default), and error_method / yield_method are columns."""
    from granshear.analysis import GroupAnalysis

    st, _ = _synthetic_store(tmp_path / "ens.h5", np.random.default_rng(5))
    kw = {} if error == "bootstrap" else {"error": error}
    t = ensemble_table(st, edwards=False, degree=6, csv_path=tmp_path / "t.csv", **kw)
    assert len(t.rows) == 2
    for row in t.rows:
        g = row["group"]
        curves = []
        for k in range(4):
            L = st.read_log(f"{g}_s{k}")
            curves.append((L["strain"], L["stress"]))
        ga = GroupAnalysis(degree=6, error=error).compute(curves)
        for col, attr in _GROUP_COLUMNS:
            assert row[col] == getattr(ga, attr), (g, col)
        assert np.isfinite(row["eps_Y_err"]) and row["nu_err"] > 0
        assert row["error_method"] == ga.error_method == error and row["yield_method"] == ga.yield_method == "fit"
    head = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert head[:5] == ["group", "phi_g", "n_samples", "nu", "nu_err"] and head[-2:] == ["error_method", "yield_method"]


def _tiny_store(path):
    """One group of 3 noiseless curves on one grid, each with its own exponent and peak strain."""
    st = Store(path)
    eps = np.arange(0, 301) * 1e-3
    curves = []
    for k, (nu, b) in enumerate(((1.6, 0.15), (1.9, 0.17), (2.3, 0.13))):
        s = eps**nu * np.exp(-(eps / b) ** 6)
        curves.append((eps, s))
        st.create_run(f"tiny_s{k}", "aqs", {"phi_g": 0.6})
        st.append_log(f"tiny_s{k}", {"strain": eps, "stress": s})
        st.finish_run(f"tiny_s{k}", {"n_steps": eps.size})
    return st, curves


def test_ensemble_table_jackknife_by_hand(tmp_path):
    """error='jackknife' equals a hand-made leave-one-out: the mean of the other two curves, the
    nu fit and the yield point of each, sqrt((n-1)/n sum (v_i - v_mean)^2); nu_err = max(that,
    the fit's standard error of the full average)."""
    from granshear.analysis import yield_point

    st, curves = _tiny_store(tmp_path / "tiny.h5")
    eps = curves[0][0]
    Y = np.array([s for _, s in curves])
    full = Y.mean(axis=0)
    loo = [(Y.sum(axis=0) - Y[i]) / 2 for i in range(3)]

    def jk(v):
        v = np.asarray(v)
        return np.sqrt(2 / 3 * np.sum((v - v.mean()) ** 2))

    nus = [fit_nonlinear_exponent(eps, y).nu for y in loo]
    yps = [yield_point(eps, y, degree=6, n_boot=0) for y in loo]
    f = fit_nonlinear_exponent(eps, full)
    y0 = yield_point(eps, full, degree=6, n_boot=0)
    assert jk(nus) > 10 * f.nu_err  # the spread over samples, not the fit, sets the error here
    (row,) = ensemble_table(st, edwards=False, degree=6, error="jackknife").rows
    assert row["error_method"] == "jackknife" and row["n_samples"] == 3
    assert row["nu"] == pytest.approx(f.nu, rel=1e-12)
    assert row["nu_err"] == pytest.approx(max(jk(nus), f.nu_err), rel=1e-10)
    assert row["eps_Y"] == pytest.approx(y0.eps_Y, rel=1e-12)
    assert row["eps_Y_err"] == pytest.approx(jk([y.eps_Y for y in yps]), rel=1e-10)
    assert row["sigma_Y_err"] == pytest.approx(jk([y.sigma_Y for y in yps]), rel=1e-10)
    b = [e[np.argmax(-np.diff(s))] for e, s in curves]  # strain before the largest drop
    assert row["eps_b_mean"] == pytest.approx(np.mean(b)) and row["eps_b_sem"] == pytest.approx(np.std(b, ddof=1) / np.sqrt(3))
    # the default (bootstrap) is another estimate of the same spread
    (rb,) = ensemble_table(st, edwards=False, degree=6).rows
    assert rb["error_method"] == "bootstrap" and rb["nu"] == row["nu"] and rb["nu_err"] != row["nu_err"]
    assert 0.3 < rb["nu_err"] / row["nu_err"] < 3


def test_cli_analyse_table_error_option(tmp_path, capsys):
    import json

    from granshear import cli_analysis
    from granshear.analysis.group import DEFAULT_ERROR, ERROR_METHODS
    from granshear.cli import main

    assert cli_analysis.ERROR_METHODS == ERROR_METHODS and cli_analysis.DEFAULT_ERROR == DEFAULT_ERROR
    st, _ = _tiny_store(tmp_path / "tiny.h5")
    for error in ("jackknife", "bootstrap"):
        csv_path = tmp_path / f"{error}.csv"
        assert main(["analyse", "table", str(st.path), "--no-edwards", "--error", error, "--csv", str(csv_path)]) == 0
        out = capsys.readouterr().out
        (got,) = json.loads(out[: out.rindex("]") + 1])
        (want,) = ensemble_table(st, edwards=False, error=error).rows
        assert got["error_method"] == error
        for k in ("nu", "nu_err", "eps_Y", "eps_Y_err", "sigma_Y_err", "eps_b_mean"):
            assert got[k] == pytest.approx(want[k], rel=1e-12), k
        with open(csv_path) as fh:
            (r,) = list(csv.DictReader(fh))
        assert r["error_method"] == error and float(r["nu_err"]) == pytest.approx(want["nu_err"], rel=1e-9)
    with pytest.raises(SystemExit):
        main(["analyse", "table", str(st.path), "--error", "bogus"])
