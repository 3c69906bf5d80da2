"""What an engineer sees (issue 13): path quoting, network tables, study on network fidelities,
the fit-mismatch flag, per-unit simulation plots, honest messages."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from lvmg_design.errors import SpecError
from lvmg_design.paths import join_path, split_items, split_path
from lvmg_design.spec import parse_spec
from tests.conftest import PAPER


def _paper_named(tmp_path=None, **extra) -> tuple:
    """The published microgrid with loads named like the importer names them (spaces, a dot)."""
    data = yaml.safe_load(PAPER.read_text())
    data["loads"][0]["name"] = "Load R18"
    data["loads"][1]["name"] = "load.2"
    data["dgs"][0]["rating"] = "1 kVA"
    data["dgs"][1]["rating"] = "2 kVA"
    data.update(extra)
    text = yaml.safe_dump(data, sort_keys=False)
    spec = parse_spec(text)
    path = None
    if tmp_path is not None:
        path = tmp_path / "named.yaml"
        path.write_text(text)
    return spec, path


# -- 5. paths and names -------------------------------------------------------------------------


@pytest.mark.parametrize("path, parts", [
    ('loads["Load R18"].P', ["loads", "Load R18", "P"]),
    ("loads['Load R18'].P", ["loads", "Load R18", "P"]),
    ('loads."load.2".R', ["loads", "load.2", "R"]),
    ('loads["a ""q"" b"].R', ["loads", 'a "q" b', "R"]),
    ("dgs.*.coupling.Z", ["dgs", "*", "coupling", "Z"]),
    ("loads.Load R18.P", ["loads", "Load R18", "P"]),      # one shell word: a bare name may hold spaces
])
def test_split_path(path, parts):
    assert split_path(path) == parts


@pytest.mark.parametrize("bad", ["loads..P", "loads[Load].P", 'loads["x"P', ".a", "a.", 'loads["x', ""])
def test_malformed_paths_name_the_path(bad):
    with pytest.raises(SpecError) as err:
        split_path(bad)
    assert err.value.problems[0][0] == bad


def test_join_path_round_trips_and_quotes_only_where_needed():
    for parts in (["loads", "Load R18", "P"], ["loads", "load.2", "R"], ["dgs", "DG1", "coupling", "Z"],
                  ["loads", 'a "q"', "R"]):
        assert split_path(join_path(parts)) == parts
    assert join_path(["dgs", "DG1", "m"]) == "dgs.DG1.m"
    assert join_path(["loads", "Load R18", "P"]) == 'loads["Load R18"].P'


def test_event_items_keep_quoted_names_whole():
    assert split_items('t=0.5 loads["Load R18"].R=30, trip=DG2') == [
        "t=0.5", 'loads["Load R18"].R=30', "trip=DG2"]
    with pytest.raises(SpecError):
        split_items('t=0.5 loads["Load R18.R=30')


def test_quoted_names_in_spec_paths():
    spec, _ = _paper_named()
    assert spec.get('loads["Load R18"].R') == [47.0]
    assert spec.get("loads['load.2'].R") == [47.0]
    s2 = spec.replace('loads["load.2"].R', 30.0)
    assert s2.get('loads."load.2".R') == [30.0] and s2.get('loads["Load R18"].R') == [47.0]
    with pytest.raises(SpecError) as err:
        spec.get("loads.load.2.R")           # unquoted, the dot splits the name: no such load
    assert "no loads item named 'load'" in err.value.one_line()


def test_quoted_event_path_changes_that_load():
    from lvmg_design.simulate import _apply, _State, parse_event

    spec, _ = _paper_named()
    ev = parse_event('t=0.1 loads["Load R18"].R=40')
    assert ev.changes == (('loads["Load R18"].R', "40"),)
    st = _apply(_State(spec, 1.0, {}), ev)
    assert st.spec.get('loads["Load R18"].R') == [40.0] and st.spec.get('loads["load.2"].R') == [47.0]


def test_quoted_tolerance_key_is_studied(tmp_path):
    from lvmg_design.study import run_study, varied_fields

    spec, _ = _paper_named(tolerances={'loads["Load R18"].R': 0.2, "loads['load.2'].R": 0.1})
    v = varied_fields(spec)
    assert [x.path for x in v] == ['loads["Load R18"].R', 'loads["load.2"].R']
    assert [x.nominal for x in v] == [47.0, 47.0]
    res = run_study(spec, 50, seed=3)
    assert res.samples == 50 and set(res.to_dict()["tolerances"]) == {x.path for x in v}


def test_sweep_param_with_a_quoted_name_and_scale(run_cli, tmp_path):
    _, path = _paper_named(tmp_path)
    code, out, err = run_cli("sweep", path, "--param", 'loads["Load R18"].R', "--from", "30", "--to", "60",
                             "--steps", "3", "--json")
    assert code == 0, err
    assert json.loads(out)["param"] == 'loads["Load R18"].R'
    code, _, err = run_cli("sweep", path, "--param", "dgs.DG1.m", "--scale", "dgs.*.m", "--from", "1",
                           "--to", "2", "--steps", "3")
    assert code == 2 and "--param" in err


def test_sweep_scale_keeps_the_ratios_of_different_values(paper_spec):
    """--scale multiplies every matched value; --param sets them equal. Reference: spec.scale by hand."""
    from lvmg_design.analysis import analyze
    from lvmg_design.sweep import sweep

    res = sweep(paper_spec, "dgs.*.coupling.Z", 0.5, 2.0, 4, scale=True)
    assert res.scale and res.to_dict()["mode"] == "scale" and res.param_label == "factor on dgs.*.coupling.Z (-)"
    for p in res.points:
        ref = analyze(paper_spec.scale("dgs.*.coupling.Z", p.value), participation=False).scenarios[0]
        # the same analysis of the same spec: identical up to round-off
        assert abs(p.critical - ref.modal.critical.eigenvalue) < 1e-9 * abs(p.critical)
    z1, z2 = paper_spec.get("dgs.*.coupling.Z")
    s = paper_spec.scale("dgs.*.coupling.Z", 2.0)
    # DG1 and DG2 have different couplings: scaling keeps them apart (setting would make them equal)
    assert s.get("dgs.*.coupling.Z") == pytest.approx([2 * z1, 2 * z2], rel=1e-12) and z1 != z2


# -- 1. network tables -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_network():
    from lvmg_design.analysis import analyze
    from lvmg_design.spec import load_spec

    return analyze(load_spec(PAPER), model="network-dynamic")


def test_branch_flows_balance_power(paper_network):
    """Independent check: the DGs' power = load + losses (every branch), and each line's loss is the
    difference of its end flows."""
    for s in paper_network.scenarios:
        ex = s.op.extra
        br = ex["branches"]
        P_dg = float(np.sum(s.op.P))
        P_loads = sum(b["P_from"] for b in br if b["kind"] in ("load", "shunt"))
        P_loss = ex["losses"]["P_couplings"] + ex["losses"]["P_lines"]
        # the power flow converges to 1e-11 relative: balances hold to 1e-8 of the delivered power
        assert abs(P_dg - P_loads - P_loss) < 1e-8 * P_dg
        for b in br:
            if b["kind"] in ("line", "coupling"):
                assert abs(b["P_from"] - b["P_to"] - b["P_loss"]) < 1e-8 * P_dg
        # the terminal power of each DG (its coupling's sending end) is the operating point's P
        for i, name in enumerate(s.op.names):
            row = next(b for b in br if b["kind"] == "coupling" and b["name"] == name)
            assert row["P_from"] == pytest.approx(float(s.op.P[i]), rel=1e-9)
        # delta = theta - (angle of E to its node), as eq. (8) defines it
        for i, ca in enumerate(ex["coupling_angles"]):
            assert ca["theta"] - ca["E_angle_to_node"] == pytest.approx(float(s.op.delta[i]), abs=1e-12)


def test_analyze_text_and_report_show_nodes_and_losses(paper_network, tmp_path):
    from lvmg_design.report import write_report
    from lvmg_design.spec import load_spec
    from lvmg_design.text import analysis_lines

    text = "\n".join(analysis_lines(paper_network))
    assert "V_L: |V| at the reference node bus1" in text
    assert "angle (deg, to bus1)" in text and "losses: couplings" in text and "line12" in text
    assert "delta = theta - E∠node" in text
    tables = paper_network.tables()
    assert {"Nodes", "Branches", "Losses", "Angles"} <= set(tables)
    assert "|V| (V)" in tables["Nodes"].columns and "P loss (W)" in tables["Branches"].columns
    written = write_report(tmp_path / "a.md", load_spec(PAPER), paper_network, "lvmg-design analyze x")
    md = (tmp_path / "a.md").read_text()
    assert "## Nodes" in md and "## Losses" in md and any(p.suffix == ".png" for p in written)


def test_simplified_text_defines_v_l_without_network_tables(paper_spec):
    from lvmg_design.analysis import analyze
    from lvmg_design.text import analysis_lines

    res = analyze(paper_spec)
    text = "\n".join(analysis_lines(res))
    assert "common load-bus voltage" in text and "includes the coupling angle" in text
    assert "Nodes" not in res.tables()


# -- 2. study on network fidelities ---------------------------------------------------------------


def test_network_study_matches_the_full_model_per_sample():
    """The compiled parametric path against NetworkModel rebuilt on each sample's spec."""
    from lvmg_design.study import _network_evaluator, _parameters, draw_factors, problem_of, sample_spec

    spec, _ = _paper_named(tolerances={"dgs.*.coupling.Z": 0.3, "dgs.*.m": 0.2})
    for model in ("network-static", "network-dynamic"):
        pr = problem_of(spec, model=model)
        F = draw_factors(pr, 3, 5)
        ev = _network_evaluator(pr)
        par = _parameters(pr, F)
        for k in range(3):
            a = ev.evaluate(0, ev.parameter_vector(0, par, k))
            b = ev.evaluate_spec(sample_spec(pr, F[k]), 0)
            assert a is not None and b is not None
            slow_a = a["lam"][np.abs(a["lam"]) < 1e4]
            slow_b = b["lam"][np.abs(b["lam"]) < 1e4]
            assert slow_a.size == slow_b.size
            # the same equations by two code paths; network-dynamic's A has entries up to ~1e10
            # (shunt), so LAPACK's eigenvalues carry ~eps·|A| ≈ 1e-6 absolute error: 1e-5 relative
            for lam in slow_a:
                assert np.min(np.abs(slow_b - lam)) < 1e-5 * abs(lam)
            assert a["w_e"] == pytest.approx(b["w_e"], rel=1e-10)


def test_cli_study_network_dynamic(run_cli, tmp_path):
    _, path = _paper_named(tmp_path, tolerances={"dgs.*.coupling.Z": 0.3, 'loads["Load R18"].R': 0.2})
    code, out, err = run_cli("study", path, "--samples", "6", "--model", "network-dynamic", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "network-dynamic" and doc["samples"] == 6
    assert all(sc["equilibrium_method"] == "power-flow" for sc in doc["worst"]["scenarios"])
    code, _, err = run_cli("study", path, "--samples", "2", "--model", "detailed")
    assert code == 2


# -- 4. the fit-mismatch flag ----------------------------------------------------------------------


def _result_with_fit(paper_spec, fit: complex, critical: complex, others=(), excursion=0.01):
    from lvmg_design.simulate import ModeFit, simulate

    base = simulate(paper_spec, events=["t=0.05 load_scale=1.02"], t_end=0.3, dt=2e-3)
    import dataclasses

    return dataclasses.replace(base, fit=ModeFit(fit, 4, 1e-6, (0.05, 0.3), 100), critical_after=critical,
                               eigenvalues_after=(critical, critical.conjugate(), *others), excursion=excursion)


def test_fit_within_tolerance_is_not_flagged(paper_spec):
    from lvmg_design.simulate import FIT_TOLERANCE

    r = _result_with_fit(paper_spec, -14.0 + 79.9j, -14.0 + 80.0j)
    ag = r.agreement()
    assert ag["relative_error"] < FIT_TOLERANCE and not ag["mismatch"] and ag["likely_cause"] is None
    assert "within the 2 % tolerance" in ag["regime"]


def test_fit_mismatch_names_a_second_mode(paper_spec):
    crit = -14.33 + 21.0j
    # the fit is 1 % from another eigenvalue and 20 % from the critical one
    r = _result_with_fit(paper_spec, -17.0 + 23.0j, crit, others=(-17.1 + 23.1j, -100 + 0j))
    ag = r.agreement()
    assert ag["mismatch"] and ag["tolerance"] == 0.02
    assert ag["likely_cause"].startswith("a second mode: the fit follows -17.1")
    assert ag["regime"].startswith("FIT MISMATCH")


def test_fit_mismatch_names_close_modes(paper_spec):
    """The CIGRE case: three droop modes within 30 % of each other, the fit 3.5 % off."""
    crit = -14.33 + 21.0j
    r = _result_with_fit(paper_spec, -13.67 + 21.61j, crit, others=(-15.0 + 23.25j, -15.38 + 26.41j))
    ag = r.agreement()
    assert ag["mismatch"] and "lie(s) within 30 %" in ag["likely_cause"]


def test_fit_mismatch_large_step_is_nonlinearity(paper_spec):
    r = _result_with_fit(paper_spec, -12.0 + 70.0j, -14.0 + 80.0j, excursion=0.4)
    ag = r.agreement()
    assert ag["mismatch"] and ag["likely_cause"].startswith("nonlinearity: the power excursion (40.0 %)")
    assert "large disturbance" in ag["regime"]


def test_paper_small_step_is_not_flagged(paper_spec):
    from lvmg_design.simulate import simulate

    r = simulate(paper_spec, events=["t=0.05 load_scale=1.02"], t_end=1.0, dt=2e-3)
    assert not r.agreement()["mismatch"]


# -- 3. per-unit simulation plots --------------------------------------------------------------------


def test_time_response_per_unit_and_tripped_unit_out_of_autoscale(tmp_path):
    from lvmg_design.report.plots import draw_response, new_figure, time_response
    from lvmg_design.report.simulation_plots import plot_simulation
    from lvmg_design.simulate import simulate

    spec, _ = _paper_named()
    r = simulate(spec, events=["t=0.1 trip=DG1"], t_end=0.4, dt=2e-3)
    assert r.per_unit_ok and r.ratings == (1000.0, 2000.0)
    frame = r.frame()
    assert np.allclose(frame["P (pu of rating)"], frame["P (W)"] / np.tile([1000.0, 2000.0], r.t.size))
    for per_unit in (True, False):
        fig = new_figure()
        ax_f, ax_p = fig.subplots(2, 1)
        series = [{"label": u, "t": r.t, "f": r.w[:, j] / (2 * math.pi), "P": r.P[:, j], "online": r.online[:, j],
                   "rating": r.ratings[j], "color": f"C{j}", "style": "-"} for j, u in enumerate(r.units)]
        draw_response(ax_f, ax_p, series, per_unit)
        on = r.online[:, 1]
        P2 = r.P[:, 1] / (2000.0 if per_unit else 1.0)
        lo, hi = ax_p.get_ylim()
        # the autoscale is the online data (DG2 throughout, DG1 before its trip), padded by 6 %
        P_on = np.concatenate([r.P[r.online[:, 0], 0] / (1000.0 if per_unit else 1.0), P2[on]])
        span = P_on.max() - P_on.min()
        assert lo == pytest.approx(P_on.min() - 0.06 * span) and hi == pytest.approx(P_on.max() + 0.06 * span)
        flo, fhi = ax_f.get_ylim()
        f_off = r.w[~r.online[:, 0], 0] / (2 * math.pi)
        assert f_off.max() > fhi            # the tripped unit drifts to w_s, beyond the axis
        assert ax_p.get_ylabel() == ("P (pu of the DG's rating)" if per_unit else "P (W)")
        assert "DG1 (tripped)" in [ln.get_label() for ln in ax_f.lines]
    png = plot_simulation(r, tmp_path / "pu.png")
    png_si = plot_simulation(r, tmp_path / "si.png", per_unit=False)
    assert png.stat().st_size > 10_000 and png_si.stat().st_size > 10_000
    time_response(frame, None, "t", tmp_path / "tr.png")
    assert (tmp_path / "tr.png").stat().st_size > 10_000


def test_cli_simulate_plot_units(run_cli, tmp_path):
    _, path = _paper_named(tmp_path)
    code, _, err = run_cli("simulate", path, "--t-end", "0.2", "--event", "t=0.1 load_scale=1.1",
                           "--plot", tmp_path / "p.png", "--plot-units", "si")
    assert code == 0, err and (tmp_path / "p.png").exists()
    code, _, err = run_cli("simulate", path, "--t-end", "0.2", "--plot-units", "kw")
    assert code == 2 and "--plot-units" in err


# -- 4. other messages ----------------------------------------------------------------------------


def _t(value, status):
    from lvmg_design.design.records import StageStatus

    return StageStatus("smoothing", value, status)


def test_solver_status_folds_stage_labels():
    from lvmg_design.design.records import stages_status
    from lvmg_design.text import message_text, stages_text

    two = (_t(0.1, "Solve_Succeeded"), _t(0, "Solve_Succeeded"))
    assert stages_status(two) == "t=0.1: Solve_Succeeded; t=0: Solve_Succeeded"          # the JSON's string
    assert stages_text(two) == "Solve_Succeeded (each of 2 smoothing stages)"
    mixed = (_t(0.1, "Solve_Succeeded"), _t(0, "Maximum_Iterations_Exceeded"))
    assert stages_text(mixed) == "Maximum_Iterations_Exceeded (last of 2 smoothing stages; before: Solve_Succeeded)"
    assert stages_text((_t(0, "Solve_Succeeded"),)) == "Solve_Succeeded"        # the spectral rows: one stage
    assert message_text("Solve_Succeeded") == "Solve_Succeeded"                 # a plain status as it is
    # a status with no stages is not parsed: its "; " and ":" stay (the modal SQP's retreat)
    modal = "modal SQP: converged; moved 1.0e-03 along its ray into the verification's feasible set"
    assert message_text(modal) == modal


def test_epsilon_stages_fold_in_the_text():
    from lvmg_design.design.records import Message, StageStatus, stages_status
    from lvmg_design.text import message_text, stages_text

    eps = tuple(StageStatus("epsilon", e, "Solve_Succeeded", k)
                for e, k in zip((0.1, 0.03, 0.01, 0.003), (14, 11, 10, 14), strict=True))
    stopped = (*eps, StageStatus("epsilon", 1e-3, "Maximum_Iterations_Exceeded", 60))
    # the JSON's string: every stage's label with its iterations, as ssa_stages.solve wrote it before
    assert stages_status(stopped) == ("eps=0.1: Solve_Succeeded (14 it); eps=0.03: Solve_Succeeded (11 it); "
                                      "eps=0.01: Solve_Succeeded (10 it); eps=0.003: Solve_Succeeded (14 it); "
                                      "eps=0.001: Maximum_Iterations_Exceeded (60 it)")
    assert stages_text(stopped) == ("Maximum_Iterations_Exceeded (last of 5 ε stages, ε_rel 0.1 to 0.001; "
                                    "before: Solve_Succeeded x4)")
    assert stages_text(eps) == "Solve_Succeeded (each of 4 ε stages, ε_rel 0.1 to 0.003)"
    budget = (eps[0], StageStatus("epsilon", 0.03, "wall time"))       # the budget ran out before a stage
    assert stages_status(budget) == "eps=0.1: Solve_Succeeded (14 it); eps=0.03: wall time"
    assert stages_text(budget) == "wall time (last of 2 ε stages, ε_rel 0.1 to 0.03; before: Solve_Succeeded)"
    # in a reason: the JSON keeps the labels, the text folds them
    why = Message("IPOPT stopped (", stopped, "); its last iterate is verified")
    assert why == f"IPOPT stopped ({stages_status(stopped)}); its last iterate is verified"
    assert message_text(why) == ("IPOPT stopped (Maximum_Iterations_Exceeded (last of 5 ε stages, ε_rel 0.1 to "
                                 "0.001; before: Solve_Succeeded x4)); its last iterate is verified")


def test_design_text_folds_the_stages_the_json_keeps():
    import json

    from lvmg_design.design import min_z
    from tests.conftest import bus_fleet_spec

    spec = bus_fleet_spec(3, name="bus")
    for form, label in (("spectral", "t="), ("ssa", "eps=")):
        r = min_z(spec, formulation=form, sdp=False)
        doc = json.loads(json.dumps(r.to_dict()))
        status = doc["solver"]["return_status"]
        assert status.startswith(label) and doc["continuation"][-1]["solver_status"] == status
        ipopt = next(line for line in r.text().splitlines() if line.startswith("  IPOPT: "))
        assert "t=" not in ipopt and "eps=" not in ipopt                    # the labels are the JSON's only
        assert ipopt.startswith(f"  IPOPT: {status.rsplit(': ', 1)[-1].split(' (')[0]}")    # the last stage's


def test_skipped_sdp_says_why():
    from lvmg_design.certify import sdp_certificate

    M = -np.eye(40)
    assert "40 states, above the 30" in sdp_certificate(M).status
    assert "not requested" in sdp_certificate(M, -1).status


def test_importer_warns_when_ratings_cannot_carry_the_load():
    from lvmg_design.importers.pandapower import rating_warnings

    spec = {"dgs": [{"name": "DG1", "rating": 30.0}, {"name": "DG2", "rating": 50e3}],
            "loads": [{"P": 80e3, "Q": 20e3}]}
    (w,) = rating_warnings(spec)
    assert "cannot carry it" in w and "DG1 has 30 VA" in w
    spec["dgs"][1]["rating"] = 200e3
    (w,) = rating_warnings(spec)           # enough in total, but 30 VA is implausible
    assert "DG1 is rated 30 VA" in w
    spec["dgs"][0]["rating"] = 30e3
    assert rating_warnings(spec) == []


def test_network_study_on_dask_gives_identical_numbers():
    distributed = pytest.importorskip("distributed")
    from lvmg_design.study import run_study

    spec, _ = _paper_named(tolerances={"dgs.*.coupling.Z": 0.3, 'loads["Load R18"].R': 0.2})
    local = run_study(spec, 25, seed=4, model="network-static")          # batches of 20 and 5
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_study(spec, 25, seed=4, model="network-static", scheduler=cluster.scheduler_address)
    for key, value in local.values.items():
        assert np.array_equal(value, remote.values[key], equal_nan=value.dtype.kind == "f"), key


def test_eigenvalue_plots_split_only_modes_decades_away():
    from lvmg_design.report.plots import _panels, slow_cutoff
    from lvmg_design.spec import load_spec

    cut = slow_cutoff(load_spec(PAPER))
    assert cut == pytest.approx(318.5)                       # 10 · w_f
    _, _, fast_ax, fast = _panels(np.array([-14.0, -900.0]), cut, 7, 5)
    assert fast_ax is None and not fast.any()                # within a decade: one panel
    _, _, fast_ax, fast = _panels(np.array([-14.0, -900.0, -1e12]), cut, 7, 5)
    assert fast_ax is not None and list(fast) == [False, True, True]


def test_reasons_lose_stage_labels():
    from lvmg_design.design.records import Message
    from lvmg_design.text import message_text

    stages = (_t(0.1, "Solve_Succeeded"), _t(0, "Infeasible_Problem_Detected"))
    reason = Message("min-Z: IPOPT reported ", stages, ", but the answer failed")
    assert reason == ("min-Z: IPOPT reported t=0.1: Solve_Succeeded; t=0: Infeasible_Problem_Detected, but the "
                      "answer failed")                                               # the JSON's string
    assert message_text(reason) == ("min-Z: IPOPT reported Infeasible_Problem_Detected (last of 2 smoothing "
                                    "stages; before: Solve_Succeeded), but the answer failed")
    # composed of composed messages (the warning of a feasible status joins its reasons)
    both = Message("status feasible: ", Message.joined("; ", [reason, "a 1 % step still meets the constraints"]))
    assert both == f"status feasible: {reason}; a 1 % step still meets the constraints"
    assert message_text(both) == f"status feasible: {message_text(reason)}; a 1 % step still meets the constraints"
    assert message_text("no label here: fine") == "no label here: fine"
