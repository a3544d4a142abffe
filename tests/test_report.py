"""Tests of benchmarks/report.py on synthetic run folders with known answers."""

import json
import os
import re
import sys

import numpy as np
import pytest
from conftest import ROOT, load_benchmark

pytest.importorskip("rliable", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")
pytest.importorskip("matplotlib", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")
scipy_stats = pytest.importorskip("scipy.stats")

report = load_benchmark("report")

REPS = 50


def write_run(
    root,
    name,
    successes,
    *,
    env_id="PandaSlide-v3",
    seed=0,
    her=True,
    per=False,
    hier=False,
    ise="none",
    algo="sac",
    config=None,
    steps=None,
    returns=None,
    finished=True,
):
    d = os.path.join(str(root), name)
    os.makedirs(d, exist_ok=True)
    args = {
        "env_id": env_id,
        "seed": seed,
        "total_timesteps": 1000 * len(successes),
        "her": her,
        "per": per,
        "hier": hier,
        "ise": ise,
        "algo": algo,
        "exp_name": f"{algo}_hier",
    }
    if config is not None:
        args["config"] = config
    with open(os.path.join(d, "args.json"), "w") as f:
        json.dump(args, f)
    steps = steps if steps is not None else [1000 * (i + 1) for i in range(len(successes))]
    returns = returns if returns is not None else [-50.0 + 40.0 * s for s in successes]
    with open(os.path.join(d, "eval.csv"), "w") as f:
        f.write("global_step,success_rate,mean_return,mean_length\n")
        for st, s, r in zip(steps, successes, returns):
            f.write(f"{st},{s},{r},50.0\n")
    if finished:
        with open(os.path.join(d, "summary.json"), "w") as f:
            json.dump({"done": True}, f)
    return d


def write_seeds(root, prefix, bests, lasts=None, **kw):
    """One run per seed; each run's curve is [0, best, last] so best and last differ."""
    lasts = lasts if lasts is not None else [b / 2 for b in bests]
    for seed, (best, last) in enumerate(zip(bests, lasts)):
        write_run(root, f"{prefix}/seed{seed}", [0.0, best, last], seed=seed, **kw)


def summarize(root, **kw):
    evals, notes = report.load_runs([str(root)])
    kw.setdefault("reps", REPS)
    return report.build_summary(evals, notes=notes, **kw)


def entry(s, config, env="PandaSlide-v3"):
    return s["envs"][env].loc[config]


# ----------------------------------------------------------------------------- labels


def test_label_modes_and_defaults_are_the_components_and_scripts():
    import buffers
    import curriculum

    labels = report.labels
    assert (labels.LAMBDA_MODES, labels.XI_MODES) == (buffers.LAMBDA_MODES, buffers.XI_MODES)
    assert ("none", *labels.ISE_MODES) == curriculum.ISE_MODES  # an ISE / HiER+ label names a curriculum
    parsed = labels.parse_config("HiER [lambda=fix -20, xi=fix 0.5]")
    assert parsed == labels.parse_config("HiER [lambda=fix, xi=fix]")  # the scripts' Z_lambda and Z_xi drop out


@pytest.mark.parametrize(
    "her,per,hier,ise,expected",
    [
        (False, False, False, "none", "Baseline"),
        (True, False, False, "none", "Baseline [HER]"),
        (False, True, False, "none", "Baseline [PER]"),
        (True, True, False, "none", "Baseline [HER & PER]"),
        (False, False, True, "none", "HiER"),
        (True, False, True, "none", "HiER [HER]"),
        (False, False, False, "self-paced", "ISE"),
        (True, False, False, "predefined", "ISE [HER]"),
        (False, True, False, "control", "ISE [PER]"),
        (False, False, True, "self-paced", "HiER+"),
        (True, False, True, "self-paced", "HiER+ [HER]"),
        (True, True, True, "control", "HiER+ [HER & PER]"),
    ],
)
def test_run_label_from_flags(her, per, hier, ise, expected):
    assert report.labels.run_label({"her": her, "per": per, "hier": hier, "ise": ise, "algo": "sac"}) == expected


def test_run_label_algo_prefix_config_and_string_flags():
    run_label = report.labels.run_label
    assert run_label({"her": True, "hier": True, "ise": "self-paced", "algo": "td3"}) == "TD3 HiER+ [HER]"
    assert run_label({"algo": "ddpg", "ise": "none"}) == "DDPG Baseline"
    assert run_label({"her": True}) == "Baseline [HER]"  # algo defaults to sac, ise to none
    assert run_label({"her": "True", "per": "false", "hier": "1", "ise": "None"}) == "HiER [HER]"
    assert run_label({"config": "HiER+ [HER] (control)", "hier": False}) == "HiER+ [HER] (control)"
    assert run_label({"config": "", "her": True}) == "Baseline [HER]"
    assert run_label({"config": "HiER+", "algo": "td3"}) == run_label({"config": "TD3 HiER+", "algo": "td3"})


# ----------------------------------------------------------------------------- statistics


def test_known_answers_best_protocol(tmp_path):
    write_seeds(tmp_path, "a", [0.2, 0.4, 0.6, 0.8])
    e = entry(summarize(tmp_path), "Baseline [HER]")
    x = np.array([0.2, 0.4, 0.6, 0.8])
    assert e["n_runs"] == 4 and e["seeds"] == [0, 1, 2, 3]
    assert e["iqm"] == pytest.approx(scipy_stats.trim_mean(x, 0.25)) == pytest.approx(0.5)
    assert e["mean"] == pytest.approx(0.5) and e["median"] == pytest.approx(0.5)
    assert e["og"] == pytest.approx(np.mean(1 - x))
    assert e["max"] == pytest.approx(0.8) and e["std"] == pytest.approx(np.std(x))
    assert e["last_success"] == pytest.approx(np.mean(x / 2))
    assert e["last_return"] == pytest.approx(np.mean(-50 + 40 * x / 2))


def test_known_answers_asymmetric_and_last_metric(tmp_path):
    bests, lasts = [0.0, 0.1, 0.2, 0.9], [0.0, 0.05, 0.2, 0.3]
    write_seeds(tmp_path, "a", bests, lasts)
    e = entry(summarize(tmp_path), "Baseline [HER]")
    assert e["iqm"] == pytest.approx(0.15)  # trim one of four at each end: mean(0.1, 0.2)
    assert e["mean"] == pytest.approx(0.3) and e["og"] == pytest.approx(0.7)
    assert e["median"] == pytest.approx(0.15)  # median over runs, not rliable's median of task means
    el = entry(summarize(tmp_path, metric="last"), "Baseline [HER]")
    assert el["mean"] == pytest.approx(np.mean(lasts))
    assert el["iqm"] == pytest.approx(scipy_stats.trim_mean(lasts, 0.25)) and el["max"] == pytest.approx(0.3)


def test_optimality_gap_clips_at_target():
    assert report.per_env_metrics(np.array([[1.0], [1.0], [0.5], [0.5]]))[3] == pytest.approx(0.25)
    assert report.per_env_metrics(np.array([[1.2], [0.8]]))[3] == pytest.approx(0.1)  # 1.2 clipped to 1.0


def test_cis_contain_point_and_are_deterministic(tmp_path):
    write_seeds(tmp_path, "a", [0.2, 0.4, 0.6, 0.8])
    write_seeds(tmp_path, "b", [0.5, 0.55, 0.7, 0.9], hier=True)
    s1, s2 = summarize(tmp_path, seed=3), summarize(tmp_path, seed=3)
    for table in (s1["envs"]["PandaSlide-v3"], s1["aggregate"]):
        for k in report.METRICS:
            assert (table[k + "_lo"] <= table[k]).all() and (table[k] <= table[k + "_hi"]).all()
            assert (0 <= table[k + "_lo"]).all() and (table[k + "_hi"] <= 1).all()
    assert s1["envs"]["PandaSlide-v3"].equals(s2["envs"]["PandaSlide-v3"])
    assert (s1["envs"]["PandaSlide-v3"].iqm_lo < s1["envs"]["PandaSlide-v3"].iqm_hi).all()  # 4 distinct values


def test_grouping_across_seeds_and_envs(tmp_path):
    for env in ("PandaPush-v3", "PandaSlide-v3"):
        write_seeds(tmp_path, f"{env}/base", [0.1, 0.2, 0.3], env_id=env)
        write_seeds(tmp_path, f"{env}/hier", [0.6, 0.7, 0.8], env_id=env, hier=True)
    write_seeds(tmp_path, "td3", [0.4, 0.5], env_id="PandaPush-v3", algo="td3", hier=True, ise="self-paced")
    s = summarize(tmp_path)
    assert s["envs_order"] == ["PandaPush-v3", "PandaSlide-v3"]
    assert s["configs_order"] == ["Baseline [HER]", "HiER [HER]", "TD3 HiER+ [HER]"]
    push = s["envs"]["PandaPush-v3"]
    assert push.loc["Baseline [HER]", "n_runs"] == 3 and push.loc["Baseline [HER]", "budget"] == 3000
    assert push.loc["TD3 HiER+ [HER]", "n_runs"] == 2 and "TD3 HiER+ [HER]" not in s["envs"]["PandaSlide-v3"].index
    agg = s["aggregate"].loc["HiER [HER]"]
    assert agg["n_envs"] == 2 and agg["runs_per_env"] == 3 and agg["mean"] == pytest.approx(0.7)
    assert agg["iqm"] == pytest.approx(scipy_stats.trim_mean([0.6, 0.7, 0.8] * 2, 0.25))
    # one set of envs for all: TD3, run on PandaPush-v3 only, would sit beside configs scored on two envs
    assert list(s["aggregate"].index) == ["Baseline [HER]", "HiER [HER]"]
    td3 = "aggregate / TD3 HiER+ [HER]: runs at the matched budget on PandaPush-v3 only, not on all of PandaPush-v3,"
    assert f"{td3} PandaSlide-v3; left out" in s["notes"]
    # default pairs: every config vs the Baseline with the same algo and components (none for TD3 here)
    (p,) = s["probability_of_improvement"]
    assert (p["x"], p["y"], p["envs"], p["p"]) == ("HiER [HER]", "Baseline [HER]", ["PandaPush-v3", "PandaSlide-v3"], 1)


def test_default_pairs_set_an_ablation_against_its_reference(tmp_path):
    # issue 21's ablation: HiER [HER] without the evaluation episodes in B_hier, next to HiER [HER] and Baseline [HER]
    write_seeds(tmp_path, "base", [0.1, 0.2, 0.3])
    write_seeds(tmp_path, "hier", [0.6, 0.7, 0.8], hier=True)
    ablation = "HiER [HER] [hier-include-eval=false]"
    write_seeds(tmp_path, "ablation", [0.2, 0.3, 0.65], hier=True, config=ablation)
    write_seeds(tmp_path, "control", [0.5, 0.6], hier=True, ise="control", config="ISE [HER] [ise=control]")
    s = summarize(tmp_path)
    poi = {(p["x"], p["y"]): p for p in s["probability_of_improvement"]}
    control = ("ISE [HER] [ise=control]", "Baseline [HER]")  # no plain ISE [HER] ran: no pair with it
    hier = ("HiER [HER]", "Baseline [HER]")
    assert list(poi) == [hier, (ablation, "Baseline [HER]"), control, (ablation, "HiER [HER]")]
    assert poi[(ablation, "HiER [HER]")]["p"] == pytest.approx(1 / 9)  # only 0.65 > 0.6, of 3 x 3 pairs
    assert poi[(ablation, "Baseline [HER]")]["p"] == pytest.approx(7 / 9)  # 6 wins and 2 ties (a half each) of 9
    assert report.labels.default_pairs(["ISE [HER]", "ISE [HER] [ise=control]", "TD3 HiER+ [xi=prioritized]"]) == [
        ("ISE [HER] [ise=control]", "ISE [HER]")
    ]


def test_aggregate_median_is_median_of_env_means_and_unequal_counts(tmp_path):
    for env, vals in (("A-v0", [0.1, 0.3]), ("B-v0", [0.5, 0.5]), ("C-v0", [0.9, 1.0, 0.0])):
        write_seeds(tmp_path, env, vals, env_id=env)
    s = summarize(tmp_path)
    a = s["aggregate"].loc["Baseline [HER]"]
    assert a["runs_per_env"] == 2  # C-v0's third seed is left out
    assert a["median"] == pytest.approx(0.5)  # env means 0.2, 0.5, 0.95
    assert a["mean"] == pytest.approx(np.mean([0.2, 0.5, 0.95]))
    assert a["og"] == pytest.approx(1 - np.mean([0.1, 0.3, 0.5, 0.5, 0.9, 1.0]))
    assert a["last_success"] == pytest.approx(np.mean([0.05, 0.15, 0.25, 0.25, 0.45, 0.5]))  # the same 6 runs
    assert any("unequal run counts across envs, the first 2 runs" in n for n in s["notes"])
    for env, vals in (("A-v0", [0.2, 0.4]), ("B-v0", [0.6, 0.6, 0.6]), ("C-v0", [0.7, 0.8])):  # also 2 runs per env
        write_seeds(tmp_path / "h", env, vals, env_id=env, hier=True)
    notes = [n for n in summarize(tmp_path)["notes"] if "unequal run counts" in n]
    one = "aggregate / Baseline [HER], HiER [HER]: unequal run counts across envs, the first 2 runs (by seed) of each"
    assert notes == [one + " are used"]  # one note for the configs that use as many runs


def test_probability_of_improvement_values_and_custom_pairs(tmp_path):
    write_seeds(tmp_path, "y", [0.1, 0.2, 0.3])
    write_seeds(tmp_path, "x", [0.15, 0.25, 0.35], hier=True, ise="self-paced")
    s = summarize(tmp_path, pairs=[("HiER+ [HER]", "Baseline [HER]"), ("Baseline [HER]", "Baseline [HER]")])
    p1, p2 = s["probability_of_improvement"]
    assert p1["p"] == pytest.approx(6 / 9)  # P(X > Y) = U / (n_x n_y): pairs (x > y) = 3 + 2 + 1 of 9
    assert p1["p_lo"] <= p1["p"] <= p1["p_hi"]
    assert p2["p"] == pytest.approx(0.5)  # identical scores
    s2 = summarize(tmp_path, pairs=[("HiER [PER]", "Baseline [HER]")])
    assert s2["probability_of_improvement"] == [] and any("no runs for HiER [PER]" in n for n in s2["notes"])


def test_single_seed_per_config_degenerate_cis(tmp_path):
    write_run(tmp_path, "b", [0.1, 0.4, 0.3])
    write_run(tmp_path, "h", [0.2, 0.7, 0.6], hier=True)
    s = summarize(tmp_path)
    e = entry(s, "HiER [HER]")
    assert e["n_runs"] == 1 and e["iqm"] == pytest.approx(0.7) and e["std"] == 0.0
    for k in report.METRICS:
        assert e[k + "_lo"] == pytest.approx(e[k]) == pytest.approx(e[k + "_hi"])
    assert s["probability_of_improvement"][0]["p"] == pytest.approx(1.0)


def test_unfinished_short_and_empty_runs(tmp_path):
    write_run(tmp_path, "s0", [0.1, 0.5, 0.4, 0.6], seed=0)
    write_run(tmp_path, "s1", [0.2, 0.9], seed=1, finished=False)  # fewer evals, still running
    write_run(tmp_path, "s2", [0.2, 0.3, 0.3, 0.3], seed=1)  # a duplicate seed
    os.makedirs(tmp_path / "empty_run")
    (tmp_path / "empty_run" / "args.json").write_text(json.dumps({"env_id": "PandaSlide-v3", "seed": 5}))
    (tmp_path / "empty_run" / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n")
    s = summarize(tmp_path)
    e = entry(s, "Baseline [HER]")
    assert e["n_runs"] == 3 and e["n_unfinished"] == 1 and e["n_short"] == 1 and e["budget"] == 4000
    assert e["mean"] == pytest.approx((0.6 + 0.9 + 0.3) / 3)  # the unfinished run's best counts
    assert any("seed 1: unfinished (no summary.json, 2/4 evaluations)" in n for n in s["notes"])
    assert any("no evaluation rows" in n for n in s["notes"])
    assert "PandaSlide-v3 / Baseline [HER]: duplicate seeds [1]" in s["notes"]
    assert "| 3 (1 unfinished, 1 short) |" in report.render_markdown(s)


def test_eval_csv_partial_row_skipped_and_unsorted_rows(tmp_path):
    d = write_run(tmp_path, "r", [0.1])
    with open(os.path.join(d, "eval.csv"), "w") as f:
        f.write(
            "global_step,success_rate,mean_return,mean_length\n3000,0.3,-30,50\n1000,0.1,-45,50\n2000,0.5,-20,50\n4000,"
        )
    evals, _ = report.load_runs([str(tmp_path)])
    assert evals.global_step.tolist() == [1000, 2000, 3000]
    (run,) = report.per_run(evals).itertuples()
    assert (run.best, run.last, run.last_return, run.auc) == (0.5, 0.3, -30, pytest.approx(0.3))


def test_learning_curve_interpolates_without_extrapolating(tmp_path):
    write_run(tmp_path, "a", [0.0, 1.0], steps=[0, 100], seed=0)
    write_run(tmp_path, "b", [0.5], steps=[50], seed=1)
    write_run(tmp_path, "c", [0.2, 0.4], steps=[0, 200], seed=2)
    evals, _ = report.load_runs([str(tmp_path)])
    grid = report.curve_grid(evals)
    assert grid.tolist() == [0, 50, 100, 200]
    c = report.learning_curve(evals, grid, reps=100, seed=0)
    assert c.n.tolist() == [2, 3, 2, 1]
    assert c["mean"].tolist() == pytest.approx([(0.0 + 0.2) / 2, (0.5 + 0.5 + 0.25) / 3, (1.0 + 0.3) / 2, 0.4])
    assert c.lo[3] == pytest.approx(0.4) and c.hi[3] == pytest.approx(0.4)
    assert (c.lo <= c["mean"] + 1e-12).all() and (c["mean"] <= c.hi + 1e-12).all() and (c.lo < c.hi)[:3].all()


# ----------------------------------------------------------------------------- CLI, files, README


def _populate(root):
    for env in ("PandaPush-v3", "PandaSlide-v3"):
        write_seeds(root, f"{env}/base", [0.2, 0.4, 0.6, 0.8], env_id=env)
        write_seeds(root, f"{env}/hierp", [0.7, 0.8, 0.85, 0.9], env_id=env, hier=True, ise="self-paced")


@pytest.mark.slow
def test_cli_writes_report_summary_and_pngs(tmp_path, capsys):
    res = tmp_path / "results"
    _populate(res)
    write_run(res, "short", [0.1], env_id="PandaPush-v3", seed=9, finished=False)  # a matched-budget table
    out = tmp_path / "report"
    assert report.main([str(res), "--out", str(out), "--reps", str(REPS), "--seed", "1"]) == 0
    pngs = [
        "curves_PandaPush-v3.png",
        "curves_PandaSlide-v3.png",
        "aggregate_intervals.png",
        "performance_profile.png",
        "probability_of_improvement.png",
    ]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / name).stat().st_size > 1000
    s = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert s["protocol"]["metric"] == "best" and s["protocol"]["reps"] == REPS and s["protocol"]["seed"] == 1
    assert s["envs"]["PandaSlide-v3"]["Baseline [HER]"]["mean"] == pytest.approx(0.5)
    assert (
        s["matched"]["PandaPush-v3"]["budget"] == 3000 and s["envs"]["PandaPush-v3"]["Baseline [HER]"]["seeds"][-1] == 9
    )
    assert s["probability_of_improvement"][0]["x"] == "HiER+ [HER]"
    prof = s["performance_profile"]["Baseline [HER]"]["point"]
    assert prof[0] == pytest.approx(1.0) and prof[-1] == pytest.approx(0.0)
    md = (out / "report.md").read_text()
    assert "## PandaPush-v3" in md and "## Aggregate across envs" in md and "## Probability of improvement" in md
    assert "| HiER+ [HER] | 4 | 3,000 | " in md and "## Against the paper" in md and "| 0.82 (Tab. 4) |" in md
    assert "![PandaPush-v3 learning curves](curves_PandaPush-v3.png)" in md
    slide = s["paper_comparison"]["PandaSlide-v3"]
    assert list(slide["rows"]) == ["Baseline [HER]", "HiER+ [HER]"]
    assert slide["pairs"][0]["verdict"] == "agrees"  # ours 0.825 > 0.5, the paper's 0.82 > 0.37
    assert "report:" in capsys.readouterr().out


@pytest.mark.slow
def test_single_config_single_run_cli_with_plots(tmp_path):
    res = tmp_path / "results"
    write_run(res, "only", [0.1, 0.4, 0.3], her=False, hier=True)
    out = tmp_path / "o"
    assert report.main([str(res), "--out", str(out), "--reps", "20"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["configs_order"] == ["HiER"] and s["probability_of_improvement"] == []
    for name in ("curves_PandaSlide-v3.png", "aggregate_intervals.png", "performance_profile.png"):
        assert (out / name).stat().st_size > 1000
    assert "No pairs to compare" in (out / "report.md").read_text()


def test_readme_block_replaced_rest_byte_identical(tmp_path):
    res = tmp_path / "results"
    _populate(res)
    docs = tmp_path / "docs"
    docs.mkdir()
    before = "# Título\r\n\r\nintro ✓ text\r\n<!-- results:start -->\r\nold table\r\n".encode()
    after = "<!-- results:end -->\r\n\r\ntrailing  text without newline".encode()
    readme = docs / "README.md"
    readme.write_bytes(before + after)
    out = tmp_path / "out" / "rep"
    assert report.main([str(res), "--out", str(out), "--reps", "50", "--readme", str(readme), "--no-plots"]) == 0
    data = readme.read_bytes()
    start, end = b"<!-- results:start -->", b"<!-- results:end -->"
    assert data.startswith(before[: before.index(start) + len(start)]) and data.endswith(after)
    block = data[data.index(start) + len(start) : data.index(end)].decode()
    assert "old table" not in block and "### PandaSlide-v3" in block and "HiER+ [HER]" in block
    assert "Paper inside our CI" in block and "### Across envs" in block and "![" not in block
    assert "## Against the paper" not in block and "OG (best)" not in block  # the full tables stay in report.md
    assert "\n" not in block.replace("\r\n", "")  # README's CRLF line endings kept
    report.main([str(res), "--out", str(out), "--reps", "50", "--readme", str(readme), "--no-plots"])
    assert readme.read_bytes() == data  # idempotent
    summary = report.build_summary(report.load_runs([str(res)])[0], reps=20)
    assert "](../out/rep/curves_PandaSlide-v3.png)" in report.render_markdown(summary, "../out/rep/")


def test_replace_between_markers_unit():
    text = "a\n<!-- results:start -->\nx\n<!-- results:end -->\nb"
    assert report.replace_between_markers(text, "NEW\n") == "a\n<!-- results:start -->\nNEW\n<!-- results:end -->\nb"
    for bad in ("<!-- results:end --> <!-- results:start -->", text + text, "<!-- results:start -->"):
        with pytest.raises(report.ReportError):
            report.replace_between_markers(bad, "x")


def test_cli_errors_change_nothing(tmp_path, capsys):
    res = tmp_path / "results"
    _populate(res)
    readme = tmp_path / "README.md"
    readme.write_text("# README\n<!-- results:start -->\nno end marker\n")
    out = tmp_path / "out"
    assert report.main([str(res), "--out", str(out), "--readme", str(readme)]) == 2
    assert "results:end" in capsys.readouterr().err
    assert readme.read_text() == "# README\n<!-- results:start -->\nno end marker\n"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "stray.txt").write_text("not a run")
    assert report.main([str(empty), "--out", str(out)]) == 2 and "no runs found" in capsys.readouterr().err
    assert report.main([str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert report.main([str(res), "--out", str(out), "--pair", "no-separator"]) == 2
    assert "--pair 'X vs Y'" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_cli_subprocess_smoke(tmp_path):
    import subprocess

    res = tmp_path / "results"
    write_seeds(res, "b", [0.3, 0.5])
    out = tmp_path / "o"
    cmd = [
        sys.executable,
        os.path.join(ROOT, "benchmarks", "report.py"),
        str(res),
        "--out",
        str(out),
        "--reps",
        "20",
        "--metric",
        "last",
        "--no-plots",
        "--pair",
        "HiER vs Baseline [HER]",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["protocol"]["metric"] == "last"
    assert s["envs"]["PandaSlide-v3"]["Baseline [HER]"]["mean"] == pytest.approx(0.2)
    assert "P(improvement) HiER vs Baseline [HER]: no runs for HiER" in s["notes"]
    assert not any(n.endswith(".png") for n in os.listdir(out))


# ----------------------------------------------------------------------------- against the paper

# the paper's text (Horvath et al., IEEE Access 2024, as plain text with tab-separated table cells) is not in the
# repository: HIER_PAPER_TXT=<its path> runs the check of paper_results.csv against it (docs/testing.md)
PAPER_TXT = os.environ.get("HIER_PAPER_TXT")


def paper(env, config, column="iqm"):
    row = report.PAPER[(report.PAPER.task == env) & (report.PAPER.config == config)]
    assert len(row) == 1, (env, config)
    return row[column].iloc[0]


def test_paper_numbers_spot_checks():
    assert paper("PandaSlide-v3", "Baseline [HER]") == 0.37 and paper("PandaSlide-v3", "HiER [HER]") == 0.81
    assert paper("PandaSlide-v3", "HiER+ [HER]") == 0.82 and paper("PandaPush-v3", "HiER+ [HER]") == 1.00
    cols = ["mean", "median", "iqm", "og", "max", "std"]
    assert [paper("PandaPickAndPlace-v3", "HiER+ [HER]", c) for c in cols] == [0.69, 0.74, 0.71, 0.31, 0.90, 0.14]
    assert paper("PandaPush-v3", "Baseline") == 0.15 and paper("PandaSlide-v3", "HiER+ [HER & PER]") == 0.85
    assert paper("PandaSlide-v3", "ISE [PER]") == 0.44
    # Table 6 (Fetch; the paper's -v2 keyed by our -v4 ids)
    assert paper("FetchPush-v4", "HiER [HER]") == 0.98 and paper("FetchPush-v4", "Baseline [HER]") == 0.92
    assert paper("FetchSlide-v4", "HiER") == 0.56 and paper("FetchPickAndPlace-v4", "HiER [HER]") == 0.73
    assert paper("FetchPush-v4", "HiER", "paper_task") == "FetchPush-v2" and "FetchPush-v2" not in set(
        report.PAPER.task
    )
    # Table 7 (PointMaze): "rising from 0.69 to 0.89"
    assert paper("PointMaze-S-v3", "HiER [HER]") == 0.89 and paper("PointMaze-S-v3", "Baseline [HER]") == 0.69
    assert paper("PointMaze-Wall-v3", "Baseline", "mean") == 0.94
    # Table 9 (TD3 / DDPG, without HER as the authors ran them); the TD3 HiER+ Std cell is unreadable
    assert paper("PandaPush-v3", "TD3 HiER+") == 0.94 and paper("PandaPush-v3", "TD3 Baseline") == 0.36
    assert paper("PandaSlide-v3", "DDPG Baseline") == 0.56 and paper("PandaSlide-v3", "DDPG HiER+") == 0.68
    assert (
        np.isnan(paper("PandaPush-v3", "TD3 HiER+", "std")) and paper("PandaSlide-v3", "TD3 HiER+", "table") == "Tab. 9"
    )
    assert paper("PandaSlide-v3", "HiER [HER]", "table") == "Tab. 4"


def test_paper_labels_are_report_labels_and_og_is_one_minus_mean():
    P = report.PAPER
    sixteen = {
        report.labels.run_label({"her": her, "per": per, "hier": hier, "ise": ise})
        for hier in (False, True)
        for ise in ("none", "self-paced")
        for her in (0, 1)
        for per in (0, 1)
    }
    t9 = {
        report.labels.run_label({"algo": a, "hier": h, "ise": "self-paced" if h else "none"})
        for a in ("td3", "ddpg")
        for h in (False, True)
    }
    assert t9 == {"TD3 Baseline", "TD3 HiER+", "DDPG Baseline", "DDPG HiER+"}
    for env in ("PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"):
        assert set(P.config[(P.task == env) & (P.table == "Tab. 4")]) == sixteen
        assert set(P.config[(P.task == env) & (P.table == "Tab. 9")]) == t9
    for env in ("FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4", "PointMaze-Wall-v3", "PointMaze-S-v3"):
        assert set(P.config[P.task == env]) == {"Baseline", "Baseline [HER]", "HiER", "HiER [HER]"}
    assert not P.duplicated(["task", "config"]).any()
    # success rates <= 1, so OG (target 1) = 1 - mean, up to the 2-decimal rounding
    assert ((P.og - (1 - P["mean"])).abs() <= 0.0101).all()
    assert (P["median"] <= P["max"]).all() and (P.iqm <= P["max"]).all()


def test_paper_numbers_match_the_paper_text():
    import re

    if not PAPER_TXT or not os.path.isfile(PAPER_TXT):
        pytest.skip(f"needs the paper's text: HIER_PAPER_TXT=<path> (now {PAPER_TXT!r}; docs/testing.md)")
    lines = open(PAPER_TXT, encoding="utf-8").read().splitlines()
    cell = re.compile(r"-?\d\.\d\d( -?\d\.\d\d)*")
    for title, table in (
        ("TABLE 4.", "Tab. 4"),
        ("TABLE 6.", "Tab. 6"),
        ("TABLE 7.", "Tab. 7"),
        ("TABLE 9.", "Tab. 9"),
    ):
        ours = report.PAPER[report.PAPER.table == table]
        configs = list(dict.fromkeys(ours.config))  # in the table's row order
        start = next(i for i, line in enumerate(lines) if line.startswith(title))
        parsed = []
        for line in lines[start + 1 :]:
            cells = [c.strip() for c in line.split("\t") if cell.fullmatch(c.strip())]
            if len(cells) >= 6:
                parsed.append([[float(x) for x in c.split()] for c in cells[:6]])
            if len(parsed) == len(configs):
                break
        for config, text in zip(configs, parsed):
            row = ours[ours.config == config][["mean", "median", "iqm", "og", "max", "std"]].T.values.tolist()
            if config == "TD3 HiER+":  # Std cell left out (a copy of TD3 Baseline's in the text)
                assert row[:5] == text[:5] and all(np.isnan(row[5])), (table, config)
            else:
                assert row == text, (table, config)


def _pc(s, env="PandaSlide-v3"):
    pc = s["paper_comparison"][env]
    return pc, pc["rows"], {(p.a, p.b): p for p in pc["pairs"].itertuples()}


def test_paper_ordering_agrees(tmp_path):
    # paper (PandaSlide-v3 IQM): HiER+ [HER] 0.82 > HiER [HER] 0.81 > Baseline [HER] 0.37; ours the same, CIs apart
    write_seeds(tmp_path, "b", [0.10, 0.12, 0.14, 0.16])
    write_seeds(tmp_path, "h", [0.50, 0.52, 0.54, 0.56], hier=True)
    write_seeds(tmp_path, "hp", [0.80, 0.82, 0.84, 0.86], hier=True, ise="self-paced")
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s)
    assert rows.our_rank.tolist() == rows.paper_rank.tolist() == [3, 2, 1]
    assert rows.loc["HiER [HER]", "paper_iqm"] == 0.81 and rows.loc["HiER [HER]", "paper_table"] == "Tab. 4"
    assert rows.loc["HiER [HER]", "iqm"] == pytest.approx(0.53) and rows.loc["HiER [HER]", "budget"] == 3000
    assert len(pairs) == 3 and all(p.verdict == "agrees" and not p.tie_within_ci for p in pairs.values())
    assert "3 agree, 0 disagree, 0 tied in the paper; 0 within our 95% CIs and 0 more on one run" in pc["sentence"]
    assert pc["sentence"].endswith("HiER+ [HER] > Baseline [HER]: agrees; HiER+ [HER] > HiER [HER]: agrees.")
    md = report.render_markdown(s)
    assert "### PandaSlide-v3" in md.split("## Against the paper")[1]
    assert "| HiER [HER] | 4 | 3,000 | 0.530 [" in md and "| 0.81 (Tab. 4) | no | 2 | 2 |" in md
    # the paper's IQM inside our 95% CI: HiER+ [HER] 0.82 in ours around 0.83; HiER [HER] 0.81 far above ours
    assert rows.loc["HiER+ [HER]", "iqm_lo"] <= 0.82 <= rows.loc["HiER+ [HER]", "iqm_hi"]
    assert rows.paper_inside_ci.tolist() == [False, False, True]
    assert "| 0.82 (Tab. 4) | yes | 1 | 1 |" in md
    one = tmp_path / "one"  # one run: its CI is its score, so the paper's IQM is not tested against it
    write_seeds(one, "h", [0.81], hier=True)
    assert "| HiER [HER] | 1 | 3,000 | 0.810 [0.810, 0.810] | 0.81 (Tab. 4) | one run |" in report.render_markdown(
        summarize(one))


def test_paper_ordering_disagrees_and_tie_within_ci(tmp_path):
    write_seeds(tmp_path, "b", [0.80, 0.82, 0.84, 0.86])
    write_seeds(tmp_path, "h", [0.10, 0.12, 0.14, 0.16], hier=True)
    pc, rows, pairs = _pc(summarize(tmp_path))
    (p,) = pairs.values()
    assert (p.a, p.b, p.paper_order, p.our_order, p.verdict) == ("Baseline [HER]", "HiER [HER]", -1, 1, "disagrees")
    assert not p.tie_within_ci and rows.our_rank.tolist() == [1, 2] and rows.paper_rank.tolist() == [2, 1]
    assert pc["sentence"].endswith("HiER [HER] > Baseline [HER]: disagrees.")  # the paper's order
    # IQMs 0.50 vs 0.55 in the paper's order, but both CIs contain 0.5 (resamples of mostly 0.5)
    tie = tmp_path / "tie"
    write_seeds(tie, "b", [0.5, 0.5, 0.5, 0.6])
    write_seeds(tie, "h", [0.5, 0.5, 0.6, 0.6], hier=True)
    s = summarize(tie)
    pc, rows, pairs = _pc(s)
    (p,) = pairs.values()
    assert p.verdict == "agrees" and p.tie_within_ci and rows.iqm.tolist() == pytest.approx([0.5, 0.55])
    assert "1 within our 95% CIs" in pc["sentence"]
    assert "HiER [HER] > Baseline [HER]: agrees (tie within CI)" in report.render_markdown(s)


def test_paper_tie_and_missing_labels_show_dash(tmp_path):
    # PandaPush-v3: the paper has HiER [HER] = HiER+ [HER] = 1.00; an ablation label and an env it never ran
    write_seeds(tmp_path, "h", [0.90, 0.92, 0.94, 0.96], env_id="PandaPush-v3", hier=True)
    write_seeds(tmp_path, "hp", [0.20, 0.22, 0.24, 0.26], env_id="PandaPush-v3", hier=True, ise="self-paced")
    write_seeds(tmp_path, "abl", [0.5, 0.6], env_id="PandaPush-v3", config="HiER+ [HER] [ise=control]")
    write_seeds(tmp_path, "reach", [0.5, 0.6], env_id="PandaReach-v3")
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s, "PandaPush-v3")
    assert rows.index.tolist() == ["HiER [HER]", "HiER+ [HER]", "HiER+ [HER] [ise=control]"]
    assert rows.loc["HiER+ [HER] [ise=control]", ["paper_iqm", "our_rank", "paper_rank"]].isna().all()
    (p,) = pairs.values()
    assert p.verdict == "paper tie" and p.paper_order == 0 and not p.tie_within_ci
    assert rows.loc["HiER [HER]", "paper_rank"] == rows.loc["HiER+ [HER]", "paper_rank"] == 1
    assert "HiER [HER] = HiER+ [HER]: paper tie, ours resolved HiER [HER] > HiER+ [HER]" in pc["sentence"]
    reach, rrows, rpairs = _pc(s, "PandaReach-v3")
    assert rpairs == {} and reach["paper_env"] is None and "reports no numbers for PandaReach-v3" in reach["sentence"]
    md = report.render_markdown(s)
    assert "| HiER+ [HER] [ise=control] | 2 | 3,000 | 0.550 [0.500, 0.600] | - | - | - | - |" in md
    assert rows.loc["HiER+ [HER] [ise=control]", "paper_inside_ci"] is None
    assert "| Baseline [HER] | 2 | 3,000 | 0.550 [0.500, 0.600] | - | - | - | - |" in md


def test_paper_comparison_agents_apart_and_run_py_labels(tmp_path):
    # run.py's config.json says "HiER+" for a td3_hier.py run too (the table9 preset): the report names it "TD3 HiER+"
    write_seeds(tmp_path, "sac_b", [0.10, 0.12, 0.14, 0.16], config="Baseline [HER]")
    write_seeds(tmp_path, "td3_b", [0.30, 0.32], algo="td3", her=False, config="Baseline")
    write_seeds(tmp_path, "td3_h", [0.60, 0.62], algo="td3", her=False, hier=True, ise="self-paced", config="HiER+")
    write_seeds(tmp_path, "ddpg_h", [0.7], algo="ddpg", her=False, hier=True, ise="self-paced")
    s = summarize(tmp_path)
    assert s["configs_order"] == ["Baseline [HER]", "TD3 Baseline", "TD3 HiER+", "DDPG HiER+"]
    assert entry(s, "Baseline [HER]")["n_runs"] == 4  # not pooled with the TD3 runs
    pc, rows, pairs = _pc(s)
    assert list(pairs) == [("TD3 Baseline", "TD3 HiER+")] and pairs[("TD3 Baseline", "TD3 HiER+")].verdict == "agrees"
    assert rows.loc["TD3 HiER+", "paper_iqm"] == 0.54 and rows.loc["TD3 HiER+", "paper_table"] == "Tab. 9"
    assert rows.loc["Baseline [HER]", "our_rank"] == rows.loc["Baseline [HER]", "paper_rank"] == 1  # alone in SAC
    assert rows.loc["DDPG HiER+", "our_rank"] == 1 and rows.loc["DDPG HiER+", "paper_iqm"] == 0.68


def test_paper_caveat_budget_and_seeds(tmp_path):
    write_seeds(tmp_path, "b", [0.2, 0.4], env_id="FetchPush-v4")
    write_run(tmp_path, "h/s0", [0.0, 0.9, 0.8, 0.7], env_id="FetchPush-v4", hier=True, seed=0)
    pc, _, _ = _pc(summarize(tmp_path), "FetchPush-v4")
    assert pc["caveat"].startswith(  # scored at the matched budget (3,000: the Baseline's runs end there)
        "Caveat: our budget is 3,000 steps (0.6% of the paper's 500,000) and our seeds are 1-2 per config"
        " (the paper's: 10)"
    )
    assert pc["paper_env"] == "FetchPush-v2"
    assert "Note: the paper ran FetchPush-v2; we run FetchPush-v4" in report.render_markdown(summarize(tmp_path))
    pcl, _, _ = _pc(summarize(tmp_path, metric="last"), "FetchPush-v4")
    assert "Our score here is the last evaluation success rate, the paper's the best." in pcl["caveat"]
    full = tmp_path / "full"
    for seed in range(10):
        write_run(
            full, f"b/s{seed}", [0.1, 0.2 + seed / 100], steps=[250_000, 500_000], env_id="FetchPush-v4", seed=seed
        )
    pcf, rows, _ = _pc(summarize(full, reps=20), "FetchPush-v4")
    assert rows.loc["Baseline [HER]", "budget"] == 500_000 and rows.loc["Baseline [HER]", "n_runs"] == 10
    assert pcf["caveat"] == "Caveat: our budget (500,000 steps) and seeds (10) match the paper's."


def test_matched_budget_cuts_every_run_at_the_shortest(tmp_path):
    # Baseline finished 4 evals and peaked late; HiER is halfway (2 evals). At 2000 steps the Baseline's best is 0.1.
    write_run(tmp_path, "b/s0", [0.0, 0.1, 0.2, 0.6], seed=0)
    write_run(tmp_path, "b/s1", [0.1, 0.1, 0.3, 0.7], seed=1)
    write_run(tmp_path, "h/s0", [0.2, 0.4], seed=0, hier=True, finished=False)
    write_run(tmp_path, "h/s1", [0.3, 0.5], seed=1, hier=True, finished=False)
    s = summarize(tmp_path)
    m = s["matched"]["PandaSlide-v3"]
    assert entry(s, "Baseline [HER]")["mean"] == pytest.approx(0.65) and entry(s, "Baseline [HER]")["budget"] == 4000
    mb, mh = m["table"].loc["Baseline [HER]"], m["table"].loc["HiER [HER]"]
    assert m["budget"] == mb["budget"] == mh["budget"] == 2000
    assert mb["mean"] == pytest.approx(0.1) and mb["last_success"] == pytest.approx(0.1)
    assert mh["mean"] == pytest.approx(0.45)
    # the paper's order (HiER > Baseline) holds at equal steps, though the full-budget table says otherwise
    pc, rows, pairs = _pc(s)
    assert pc["budget"] == 2000 and rows.loc["Baseline [HER]", "iqm"] == pytest.approx(0.1)
    assert pairs[("Baseline [HER]", "HiER [HER]")].verdict == "agrees"
    assert pc["sentence"].startswith("On PandaSlide-v3 at the matched budget of 2,000 steps, our IQM order")
    assert pc["caveat"].startswith("Caveat: our budget is 2,000 steps (0.4% of the paper's 500,000)")
    assert len([n for n in s["notes"] if "unfinished" in n]) == 2  # the matched pass adds no second copy
    section = report.render_markdown(s).split("## PandaSlide-v3")[1].split("## Aggregate")[0]
    assert "At the matched budget of 2,000 steps (the largest step that a run of every config" in section
    assert "| Baseline [HER] | 2 | 2,000 | 0.100 [" in section and "| Baseline [HER] | 2 | 4,000 | 0.650 [" in section


def test_no_matched_table_when_budgets_are_equal_and_one_run_is_not_resolved(tmp_path):
    write_run(tmp_path, "b", [0.1, 0.2])
    write_run(tmp_path, "h", [0.3, 0.6], hier=True)
    write_run(tmp_path, "hp", [0.3, 0.5], hier=True, ise="self-paced")
    s = summarize(tmp_path)
    pc, _, pairs = _pc(s)
    assert s["matched"] == {} and pc["budget"] is None and "matched budget of" not in report.render_markdown(s)
    assert all(p.one_run and not p.tie_within_ci for p in pairs.values())  # degenerate CIs never overlap
    assert "0 within our 95% CIs and 3 more on one run of a config" in pc["sentence"]
    assert "HiER+ [HER] > Baseline [HER]: agrees (one run: not resolved)" in pc["sentence"]
    assert "HiER+ [HER] > HiER [HER]: disagrees (one run: not resolved)" in pc["sentence"]
    write_run(tmp_path, "b2", [0.1, 0.3], seed=1)
    write_run(tmp_path, "h2", [0.2, 0.5], seed=1, hier=True)
    _, _, pairs = _pc(summarize(tmp_path))
    assert not pairs[("Baseline [HER]", "HiER [HER]")].one_run and pairs[("Baseline [HER]", "HiER+ [HER]")].one_run


def test_matched_budget_leaves_out_a_run_that_has_just_started(tmp_path):
    # seed 2 of the Baseline has one evaluation: it must not drag the matched budget down to 1000 steps
    write_run(tmp_path, "b/s0", [0.0, 0.1, 0.2, 0.6], seed=0)
    write_run(tmp_path, "b/s1", [0.1, 0.1, 0.3, 0.7], seed=1)
    write_run(tmp_path, "b/s2", [0.9], seed=2, finished=False)
    write_run(tmp_path, "h/s0", [0.2, 0.4, 0.5], seed=0, hier=True, finished=False)
    s = summarize(tmp_path)
    m = s["matched"]["PandaSlide-v3"]
    assert m["budget"] == 3000 and len(m["left_out"]) == 1 and m["table"].loc["Baseline [HER]", "seeds"] == [0, 1]
    assert m["table"].loc["Baseline [HER]", "mean"] == pytest.approx(0.25)
    assert m["table"].loc["HiER [HER]", "mean"] == pytest.approx(0.5)
    assert entry(s, "Baseline [HER]")["n_runs"] == 3  # the full table keeps it
    note = "PandaSlide-v3 / Baseline [HER] seed 2: unfinished (no summary.json, 1/4 evaluations); left out of the"
    note += " matched-budget table (1,000 of 3,000 steps) - `"  # one note per run
    assert any(n.startswith(note) for n in s["notes"]) and "and 1 shorter run(s) left out" in report.render_markdown(s)


def test_an_ablation_under_way_does_not_cut_the_paper_configs_budget(tmp_path):
    # issue 21: Baseline and HiER finished 4 evals; the ablation (no paper number) is at 2. The paper's configs keep
    # their 4,000 steps; the ablation leaves the matched table, and P(ablation > HiER) is scored at 2,000 steps.
    ablation = "HiER [HER] [hier-include-eval=false]"
    for seed in (0, 1):
        write_run(tmp_path, f"b/s{seed}", [0.0, 0.1, 0.2, 0.3 + seed / 10], seed=seed)
        write_run(tmp_path, f"h/s{seed}", [0.1, 0.2, 0.5, 0.8 + seed / 10], seed=seed, hier=True)
        write_run(tmp_path, f"a/s{seed}", [0.2, 0.3], seed=seed, hier=True, config=ablation, finished=False)
    write_run(tmp_path, "h/s2", [0.1, 0.2, 0.6], seed=2, hier=True, finished=False)  # under way: left out
    s = summarize(tmp_path)
    m = s["matched"]["PandaSlide-v3"]
    assert m["budget"] == 4000 and m["set_by"] == ["Baseline [HER]", "HiER [HER]"] and len(m["left_out"]) == 3
    assert list(m["table"].index) == ["Baseline [HER]", "HiER [HER]"]
    assert m["table"].loc["HiER [HER]", "seeds"] == [0, 1]
    pc, rows, _ = _pc(s)
    assert pc["budget"] == 4000 and rows.loc["HiER [HER]", "iqm"] == pytest.approx(0.85)
    note = f"PandaSlide-v3 / {ablation} seed 0: unfinished (no summary.json); left out of the matched-budget table"
    assert any(n.startswith(note + " (2,000 of 4,000 steps) - `") for n in s["notes"])
    poi = {(p["x"], p["y"]): p for p in s["probability_of_improvement"]}
    vs_hier, vs_base = poi[(ablation, "HiER [HER]")], poi[(ablation, "Baseline [HER]")]
    assert vs_hier["budgets"] == vs_base["budgets"] == [2000] and vs_hier["runs_y"] == 3
    assert vs_hier["p"] == pytest.approx(1.0)  # at 2,000 steps: 0.3 against HiER's 0.2, three seeds
    assert vs_base["p"] == pytest.approx(1.0)  # and against the Baseline's 0.1
    assert poi[("HiER [HER]", "Baseline [HER]")]["budgets"] == [4000]
    section = report.render_markdown(s)
    assert "a run of every config of PandaSlide-v3 that the paper reports has reached;" in section
    assert f"| {ablation} | HiER [HER] | 1 | 2 / 3 | 2,000 | 1.000 [" in section
    # the aggregate, too, takes the runs at the matched budget: HiER's seed 2 under way and the ablation stay out
    agg = s["aggregate"]
    assert list(agg.index) == ["Baseline [HER]", "HiER [HER]"] and agg.loc["HiER [HER]", "runs_per_env"] == 2
    assert agg.loc["HiER [HER]", "mean"] == pytest.approx(0.85)  # seeds 0 and 1: 0.8 and 0.9
    assert f"aggregate / {ablation}: no run at the matched budget of any env yet; left out" in s["notes"]
    os.makedirs(tmp_path / "plots")
    report.make_plots(s, report.load_runs([str(tmp_path)])[0], str(tmp_path / "plots"))
    assert os.path.exists(tmp_path / "plots" / "performance_profile.png")
    # the README's view shows the matched-budget rows only, with the paper's IQM, and names the runs it leaves out
    front = report.render_front(s, "rep/")
    assert "| HiER [HER] | 2 | 4,000 | 0.850 [" in front and "| 0.81 | yes |" in front and "| 3 | 4,000 |" not in front
    assert ablation not in front.split("### Across envs")[0].split("\n\nUnder way")[0]
    left_out = ["HiER [HER] seed 2 (3,000 steps)"] + [f"{ablation} seed {seed} (2,000 steps)" for seed in (0, 1)]
    assert f"Under way or short, left out at 4,000 steps: {'; '.join(left_out)}." in front
    assert f"| {ablation} | HiER [HER] | 1 | 2 / 3 | 1.000 [" in front and "](rep/curves_PandaSlide-v3.png)" in front
    assert f"- aggregate / {ablation}: no run at the matched budget of any env yet; left out" in front


# ----------------------------------------------------------------------------- side by side with the authors' code


def write_export(root, name, successes, config="Baseline [HER]", env_id="PandaPush-v3"):
    """A run folder as the authors' code export gives it: eval.csv and config.json, no args.json."""
    d = os.path.join(str(root), name)
    os.makedirs(d)
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump({"config": config, "env_id": env_id, "seed": None}, f)
    with open(os.path.join(d, "eval.csv"), "w") as f:
        f.write("global_step,success_rate,mean_return,mean_length\n")
        f.writelines(f"{1000 * (i + 1)},{s},-40.0,45.0\n" for i, s in enumerate(successes))


def test_side_by_side_matched_budget_iqm_auc_and_agreement(tmp_path):
    a, ours = tmp_path / "authors", tmp_path / "ours"
    write_export(a, "r1", [0.2, 0.6, 0.8])
    write_export(a, "r2", [0.4, 0.6, 0.9])
    write_export(a, "short", [0.1])  # evaluated up to step 1000 only: left out
    for seed, curve in enumerate([[0.2, 0.7, 0.8, 1.0], [0.3, 0.5, 0.9, 1.0]]):  # a 4th evaluation: cut at 3000
        write_run(ours, f"b/s{seed}", curve, env_id="PandaPush-v3", seed=seed, config="Baseline [HER]")
    write_run(ours, "h/s0", [0.0, 0.0, 0.1], env_id="PandaPush-v3", config="HiER+ [HER]", hier=True, ise="self-paced")
    for d in ("b/s0", "b/s1", "h/s0"):
        open(os.path.join(ours, d, "config.json"), "w").write("{}")  # run.py writes one beside args.json
    write_run(tmp_path / "more", "b/s2", [0.1, 0.2, 0.3], env_id="PandaPush-v3", seed=2, config="Baseline [HER]")
    open(os.path.join(tmp_path, "more", "b/s2", "config.json"), "w").write("{}")
    sources = [("authors' code", str(a)), ("ours", str(ours)), ("ours", str(tmp_path / "more"))]  # "ours" pools two
    again = [("ours", f"{ours}/"), ("authors' code", str(a))]  # folders given twice (as the CLI may) load once
    side = report.side_by_side(sources + again, reps=REPS, seed=0)
    assert side["sources"] == ["authors' code", "ours"]
    base, every = side["entries"]  # HiER+ [HER] has no run of the reference: no entry
    assert (base["config"], base["budget"], base["every_run"]) == ("Baseline [HER]", 3000, False)
    assert base["left_out"] == ["authors' code: short (evaluated up to 1,000)"]
    # the run left out is scored with all the others up to the step every run reached (1000)
    assert (every["budget"], every["every_run"], every["left_out"]) == (1000, True, [])
    assert [every["rows"][n]["n_runs"] for n in side["sources"]] == [3, 3] and len(every["evals"]) == 6
    assert every["rows"]["authors' code"]["best"] == pytest.approx((0.2 + 0.4 + 0.1) / 3)
    assert every["rows"]["ours"]["best"] == pytest.approx((0.2 + 0.3 + 0.1) / 3) and every["rows"]["ours"]["agrees"]
    assert len(base["evals"]) == 5 * 3  # 2 + 3 runs of 3 evaluations, each loaded once
    ref, mine = base["rows"]["authors' code"], base["rows"]["ours"]
    assert ref["n_runs"] == 2 and mine["n_runs"] == 3 and ref["agrees"] is None
    assert ref["best"] == pytest.approx(0.85) and mine["best"] == pytest.approx(2.0 / 3)  # IQM of 2 or 3 = mean
    assert ref["auc"] == pytest.approx((1.6 / 3 + 1.9 / 3) / 2)
    assert mine["auc"] == pytest.approx((1.7 / 3 + 1.7 / 3 + 0.6 / 3) / 3)  # the 4th evaluation is past the budget
    assert mine["agrees"] is True  # [0.3, 0.9] overlaps
    md = report.render_side_by_side(side)
    assert "| PandaPush-v3 | Baseline [HER] | authors' code | 2 | 3,000 | 0.850 [" in md and "| reference |" in md
    assert "| agrees |" in md and "HiER+ [HER]" not in md
    assert "| PandaPush-v3 | Baseline [HER] | authors' code | 3 | 1,000 | 0.233 [" in md
    assert md.endswith("(evaluated up to 1,000)\n- PandaPush-v3 Baseline [HER]: the rows at 1,000 score every run, "
                       "up to that step\n")
    per_budget = report.render_side_by_side(side, per_run=True)  # a study's block: its runs at each budget
    assert "Baseline [HER] at 3,000:\n- authors' code: r1 " in per_budget and "Baseline [HER] at 1,000:" in per_budget
    far = tmp_path / "far"
    write_export(far, "r1", [0.0, 0.0, 0.0])
    write_export(far, "r2", [0.0, 0.05, 0.0])
    side = report.side_by_side([("authors' code", str(a)), ("far", str(far))], reps=REPS, seed=0)
    assert side["entries"][0]["rows"]["far"]["agrees"] is False and "| differs |" in report.render_side_by_side(side)
    assert len(side["entries"]) == 2 and side["entries"][1]["every_run"]  # the short run: scored at 1000


def test_side_by_side_tests_each_pair_one_sided_on_best_and_auc(tmp_path):
    high, low = tmp_path / "high", tmp_path / "low"
    for i in range(4):
        write_export(high, f"r{i}", [0.5 + 0.1 * i, 0.6 + 0.1 * i])
        write_export(low, f"r{i}", [0.1 * i, 0.05 * i])
    sources = [("high", str(high)), ("low", str(low))]
    side = report.side_by_side(sources, reps=REPS, seed=0, pairs=[("high", "low"), ("low", "high"), ("low", "x")])
    (entry,) = side["entries"]
    up, down = entry["tests"]  # a pair naming a source without runs is left out
    assert (up["x"], up["y"], up["n_x"], up["n_y"]) == ("high", "low", 4, 4)
    for k in ("best", "auc"):  # every run of high above every run of low: P = 1; exact one-sided p = 1 / C(8, 4)
        assert up[f"p_{k}"] == up[f"p_{k}_lo"] == 1.0 and down[f"p_{k}"] == 0.0
        assert up[f"mwu_{k}"] == pytest.approx(1 / 70) and down[f"mwu_{k}"] == pytest.approx(1.0)
    md = report.render_side_by_side(side)
    assert "| PandaPush-v3 | Baseline [HER] | 2,000 | high > low | 4 / 4 | 1.000 [1.000, 1.000] | 0.014 |" in md
    assert "one-sided Mann-Whitney p, AUC" in md and "Per run" not in md
    head = "Per run, best success / mean success over the evaluations (AUC), PandaPush-v3 Baseline [HER] at 2,000:"
    runs = report.render_side_by_side(side, per_run=True).split(head)[1].strip().splitlines()
    assert runs == ["- high: r0 0.600 / 0.550, r1 0.700 / 0.650, r2 0.800 / 0.750, r3 0.900 / 0.850",
                    "- low: r0 0.000 / 0.000, r1 0.100 / 0.075, r2 0.200 / 0.150, r3 0.300 / 0.225"]


@pytest.mark.slow
def test_side_block_writes_its_own_markers_and_the_scalars_figure(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    write_export(a, "r1", [0.2, 0.6])
    write_export(b, "r1", [0.1, 0.3])
    write_export(b, "r2", [0.0, 0.4])
    (b / "r1" / "scalars.csv").write_text("global_step,hier_buffer_size,train_success_rate\n1000,50,0.1\n2000,90,0.2\n")
    write_run(tmp_path / "ours", "s0", [0.1, 0.2], env_id="PandaPush-v3", config="Baseline [HER]")
    doc = tmp_path / "fidelity.md"
    doc.write_text("<!-- side-by-side:start -->\nmain\n<!-- side-by-side:end -->\n<!-- study:start -->\nold\n"
                   "<!-- study:end -->\n")
    argv = [str(tmp_path / "ours"), "--out", str(tmp_path / "out"), "--reps", "20", "--readme", str(doc),
            "--side-by-side", f"a={a}", f"b={b}"]
    assert report.main(argv + ["--side-pair", "a > c"]) == 2  # a name no --side-by-side gives
    assert "unknown: c" in capsys.readouterr().err
    assert report.main(argv + ["--side-pair", "a > b", "--side-block", "study"]) == 0
    text = doc.read_text()
    assert "main" in text and "old" not in text and "| a > b | 1 / 2 |" in text  # only the study's block changed
    assert "](out/side_by_side_scalars_PandaPush-v3_Baseline_HER.png)" in text
    assert (tmp_path / "out" / "side_by_side_scalars_PandaPush-v3_Baseline_HER.png").stat().st_size > 1000


def test_figure_names_keep_configs_apart():
    names = {report._safe_name(c) for c in ("HiER [HER]", "HiER+ [HER]", "HiER [HER] [hier-include-eval=false]")}
    assert len(names) == 3 and all(re.fullmatch(r"[A-Za-z0-9._-]+", n) for n in names)


@pytest.mark.slow
def test_side_by_side_cli_writes_each_block_into_its_file_and_figures(tmp_path):
    a, ours = tmp_path / "authors", tmp_path / "ours"
    write_export(a, "r1", [0.2, 0.6, 0.8])
    write_run(ours, "b/s0", [0.2, 0.7, 0.8], env_id="PandaPush-v3", config="Baseline [HER]")
    open(os.path.join(ours, "b/s0/config.json"), "w").write("{}")
    readme, fidelity = tmp_path / "README.md", tmp_path / "docs" / "fidelity.md"
    fidelity.parent.mkdir()
    readme.write_text("# R\n<!-- results:start -->\nold results\n<!-- results:end -->\ntail\n")
    fidelity.write_text("# F\n<!-- side-by-side:start -->\nstale\n<!-- side-by-side:end -->\ntail\n")
    argv = [str(ours), "--out", str(tmp_path / "out"), "--reps", "20", "--readme", str(readme), str(fidelity)]
    assert report.main(argv + ["--side-by-side", f"authors={a}", f"ours={ours}"]) == 0
    text, side = readme.read_text(), fidelity.read_text()
    assert "old results" not in text and "### PandaPush-v3" in text and "side by side" not in text
    assert "](out/curves_PandaPush-v3.png)" in text  # image links relative to README.md
    assert "stale" not in side and "| PandaPush-v3 | Baseline [HER] | authors | 1 | 3,000 |" in side
    assert "](../out/side_by_side_PandaPush-v3_Baseline_HER.png)" in side  # ... and to docs/fidelity.md
    assert "### PandaPush-v3" not in side and side.startswith("# F\n") and side.endswith("end -->\ntail\n")
    assert (tmp_path / "out" / "side_by_side_PandaPush-v3_Baseline_HER.png").stat().st_size > 1000
    json.loads((tmp_path / "out" / "side_by_side.json").read_text(), parse_constant=pytest.fail)


def test_readme_files_checked_before_any_work(tmp_path, capsys):
    res = tmp_path / "results"
    _populate(res)
    readme, fidelity, plain = tmp_path / "README.md", tmp_path / "fidelity.md", tmp_path / "plain.md"
    readme.write_text("<!-- results:start -->\nR\n<!-- results:end -->\n")
    fidelity.write_text("<!-- side-by-side:start -->\nS\n<!-- side-by-side:end -->\n")
    plain.write_text("# no markers here\n")
    out = tmp_path / "out"
    side = ["--side-by-side", f"ours={res}"]
    cases = [  # (--readme files, extra flags, words the error must name)
        ([readme], side, ["side-by-side block", str(readme)]),  # a block this run makes has no file
        ([fidelity], side, ["results block", str(fidelity)]),
        ([fidelity], [], ["results block", str(fidelity)]),
        ([readme, fidelity, plain], side, ["no block markers", str(plain)]),  # a file that holds no markers
        ([readme, tmp_path / "missing.md"], [], ["not found", "missing.md"]),
    ]
    for files, extra, words in cases:
        assert report.main([str(res), "--out", str(out), "--readme", *map(str, files), *extra]) == 2, files
        err = capsys.readouterr().err
        assert all(w in err for w in words), (files, err)
        assert not out.exists()  # nothing ran
    assert readme.read_text() == "<!-- results:start -->\nR\n<!-- results:end -->\n"
    assert fidelity.read_text() == "<!-- side-by-side:start -->\nS\n<!-- side-by-side:end -->\n"
    # without --side-by-side, a file with side-by-side markers only is left as it is
    assert report.main([str(res), "--out", str(out), "--reps", "20", "--no-plots", "--readme", str(readme),
                        str(fidelity)]) == 0
    assert "### PandaSlide-v3" in readme.read_text()
    assert fidelity.read_text() == "<!-- side-by-side:start -->\nS\n<!-- side-by-side:end -->\n"
