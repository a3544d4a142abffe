"""Tests of benchmarks/report.py on synthetic run folders with known answers."""

import json
import os
import sys

import numpy as np
import pytest
from conftest import ROOT, load_benchmark

pytest.importorskip("rliable", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")
pytest.importorskip("matplotlib", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")
scipy_stats = pytest.importorskip("scipy.stats")

report = load_benchmark("report")

REPS = 200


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
    for seed, (b, l) in enumerate(zip(bests, lasts)):
        write_run(root, f"{prefix}/seed{seed}", [0.0, b, l], seed=seed, **kw)


def summarize(root, **kw):
    runs, notes = report.load_runs([str(root)])
    kw.setdefault("reps", REPS)
    return report.build_summary(runs, notes=notes, **kw)


# ----------------------------------------------------------------------------- labels


@pytest.mark.parametrize(
    "her,per,hier,ise,expected",
    [
        (False, False, False, "none", "Baseline"),
        (True, False, False, "none", "Baseline [HER]"),
        (False, True, False, "none", "Baseline [PER]"),
        (True, True, False, "none", "Baseline [HER & PER]"),
        (False, False, True, "none", "HiER"),
        (True, False, True, "none", "HiER [HER]"),
        (False, True, True, "none", "HiER [PER]"),
        (True, True, True, "none", "HiER [HER & PER]"),
        (False, False, False, "self-paced", "ISE"),
        (True, False, False, "predefined", "ISE [HER]"),
        (False, True, False, "control", "ISE [PER]"),
        (True, True, False, "control-adaptive", "ISE [HER & PER]"),
        (False, False, True, "self-paced", "HiER+"),
        (True, False, True, "self-paced", "HiER+ [HER]"),
        (False, True, True, "predefined", "HiER+ [PER]"),
        (True, True, True, "control", "HiER+ [HER & PER]"),
    ],
)
def test_derive_label_paper_names(her, per, hier, ise, expected):
    args = {"her": her, "per": per, "hier": hier, "ise": ise, "algo": "sac"}
    assert report.derive_label(args) == expected
    assert report.config_label(args) == expected


def test_label_algo_prefix_config_override_and_string_flags():
    assert report.derive_label({"her": True, "hier": True, "ise": "self-paced", "algo": "td3"}) == "TD3 HiER+ [HER]"
    assert report.derive_label({"algo": "ddpg", "ise": "none"}) == "DDPG Baseline"
    assert report.derive_label({"her": True}) == "Baseline [HER]"  # algo defaults to sac, ise to none
    assert report.derive_label({"her": "True", "per": "false", "hier": "1", "ise": "None"}) == "HiER [HER]"
    assert report.config_label({"config": "HiER+ [HER] (control)", "hier": False}) == "HiER+ [HER] (control)"
    assert report.config_label({"config": "", "her": True}) == "Baseline [HER]"


# ----------------------------------------------------------------------------- statistics


def test_known_answers_best_protocol(tmp_path):
    write_seeds(tmp_path, "a", [0.2, 0.4, 0.6, 0.8])
    s = summarize(tmp_path)
    e = s["envs"]["PandaSlide-v3"]["Baseline [HER]"]
    x = np.array([0.2, 0.4, 0.6, 0.8])
    assert e["n_runs"] == 4
    assert e["iqm"]["point"] == pytest.approx(scipy_stats.trim_mean(x, 0.25))
    assert e["iqm"]["point"] == pytest.approx(0.5)  # mean of the middle two values
    assert e["mean"]["point"] == pytest.approx(0.5)
    assert e["median"]["point"] == pytest.approx(0.5)
    assert e["og"]["point"] == pytest.approx(np.mean(1 - x))
    assert e["max"] == pytest.approx(0.8)
    assert e["std"] == pytest.approx(np.std(x))
    assert e["mean_last_success"] == pytest.approx(np.mean(x / 2))
    assert e["mean_last_return"] == pytest.approx(np.mean(-50 + 40 * x / 2))


def test_known_answers_asymmetric_and_last_metric(tmp_path):
    bests = [0.0, 0.1, 0.2, 0.9]
    lasts = [0.0, 0.05, 0.2, 0.3]
    write_seeds(tmp_path, "a", bests, lasts)
    e = summarize(tmp_path)["envs"]["PandaSlide-v3"]["Baseline [HER]"]
    assert e["iqm"]["point"] == pytest.approx(0.15)  # trim one of four at each end: mean(0.1, 0.2)
    assert e["mean"]["point"] == pytest.approx(0.3)
    assert e["median"]["point"] == pytest.approx(0.15)  # median over runs, not rliable's median of task means
    assert e["og"]["point"] == pytest.approx(0.7)
    el = summarize(tmp_path, metric="last")["envs"]["PandaSlide-v3"]["Baseline [HER]"]
    assert el["mean"]["point"] == pytest.approx(np.mean(lasts))
    assert el["iqm"]["point"] == pytest.approx(scipy_stats.trim_mean(lasts, 0.25))
    assert el["max"] == pytest.approx(0.3)


def test_optimality_gap_clips_at_target():
    scores = np.array([[1.0], [1.0], [0.5], [0.5]])
    point = report.per_env_metric_fn(scores)
    assert point[3] == pytest.approx(0.25)
    assert report.per_env_metric_fn(np.array([[1.2], [0.8]]))[3] == pytest.approx(0.1)  # 1.2 clipped to 1.0


def test_cis_contain_point_and_are_deterministic(tmp_path):
    write_seeds(tmp_path, "a", [0.2, 0.4, 0.6, 0.8])
    write_seeds(tmp_path, "b", [0.5, 0.55, 0.7, 0.9], hier=True)
    s1 = summarize(tmp_path, seed=3)
    s2 = summarize(tmp_path, seed=3)
    for label, e in s1["envs"]["PandaSlide-v3"].items():
        for k in report.METRIC_KEYS:
            lo, hi = e[k]["ci"]
            assert lo <= e[k]["point"] <= hi, (label, k)
            assert 0.0 <= lo <= hi <= 1.0
            assert e[k]["ci"] == s2["envs"]["PandaSlide-v3"][label][k]["ci"]
        assert e["iqm"]["ci"][0] < e["iqm"]["ci"][1]  # non-degenerate with 4 distinct values
    for label, a in s1["aggregate"].items():
        for k in report.METRIC_KEYS:
            assert a[k]["ci"][0] <= a[k]["point"] <= a[k]["ci"][1]


def test_grouping_across_seeds_and_envs(tmp_path):
    for env in ("PandaPush-v3", "PandaSlide-v3"):
        write_seeds(tmp_path, f"{env}/base", [0.1, 0.2, 0.3], env_id=env)
        write_seeds(tmp_path, f"{env}/hier", [0.6, 0.7, 0.8], env_id=env, hier=True)
    write_seeds(tmp_path, "td3", [0.4, 0.5], env_id="PandaPush-v3", algo="td3", hier=True, ise="self-paced")
    s = summarize(tmp_path)
    assert s["envs_order"] == ["PandaPush-v3", "PandaSlide-v3"]
    assert s["configs_order"] == ["Baseline [HER]", "HiER [HER]", "TD3 HiER+ [HER]"]
    push = s["envs"]["PandaPush-v3"]
    assert push["Baseline [HER]"]["n_runs"] == 3 and push["Baseline [HER]"]["seeds"] == [0, 1, 2]
    assert push["Baseline [HER]"]["budget"] == 3000
    assert push["TD3 HiER+ [HER]"]["n_runs"] == 2
    assert "TD3 HiER+ [HER]" not in s["envs"]["PandaSlide-v3"]
    agg = s["aggregate"]["HiER [HER]"]
    assert agg["n_envs"] == 2 and agg["runs_per_env"] == 3
    assert agg["mean"]["point"] == pytest.approx(0.7)
    assert agg["iqm"]["point"] == pytest.approx(scipy_stats.trim_mean([0.6, 0.7, 0.8] * 2, 0.25))
    assert s["aggregate"]["TD3 HiER+ [HER]"]["n_envs"] == 1
    # default pairs: every config vs the Baseline with the same algo and components (none for TD3 here)
    pairs = [(p["x"], p["y"]) for p in s["probability_of_improvement"]]
    assert pairs == [("HiER [HER]", "Baseline [HER]")]
    assert s["probability_of_improvement"][0]["point"] == pytest.approx(1.0)
    assert s["probability_of_improvement"][0]["envs"] == ["PandaPush-v3", "PandaSlide-v3"]


def test_aggregate_median_is_median_of_env_means(tmp_path):
    for env, vals in (("A-v0", [0.1, 0.3]), ("B-v0", [0.5, 0.5]), ("C-v0", [0.9, 1.0])):
        write_seeds(tmp_path, env, vals, env_id=env)
    a = summarize(tmp_path)["aggregate"]["Baseline [HER]"]
    assert a["median"]["point"] == pytest.approx(0.5)  # env means 0.2, 0.5, 0.95
    assert a["mean"]["point"] == pytest.approx(np.mean([0.2, 0.5, 0.95]))
    assert a["og"]["point"] == pytest.approx(1 - np.mean([0.1, 0.3, 0.5, 0.5, 0.9, 1.0]))


def test_probability_of_improvement_values_and_custom_pairs(tmp_path):
    write_seeds(tmp_path, "y", [0.1, 0.2, 0.3])
    write_seeds(tmp_path, "x", [0.15, 0.25, 0.35], hier=True, ise="self-paced")
    s = summarize(tmp_path, pairs=[("HiER+ [HER]", "Baseline [HER]"), ("Baseline [HER]", "Baseline [HER]")])
    p1, p2 = s["probability_of_improvement"]
    # P(X > Y) = U / (n_x n_y): pairs (x>y) = 3 + 2 + 1 = 6 of 9
    assert p1["point"] == pytest.approx(6 / 9)
    assert p1["ci"][0] <= p1["point"] <= p1["ci"][1]
    assert p2["point"] == pytest.approx(0.5)  # identical scores
    s2 = summarize(tmp_path, pairs=[("HiER [PER]", "Baseline [HER]")])
    assert s2["probability_of_improvement"] == []
    assert any("no runs for HiER [PER]" in n for n in s2["notes"])


def test_single_seed_per_config_degenerate_cis(tmp_path):
    write_run(tmp_path, "b", [0.1, 0.4, 0.3])
    write_run(tmp_path, "h", [0.2, 0.7, 0.6], hier=True)
    s = summarize(tmp_path)
    e = s["envs"]["PandaSlide-v3"]["HiER [HER]"]
    assert e["n_runs"] == 1
    for k in report.METRIC_KEYS:
        assert e[k]["ci"][0] == pytest.approx(e[k]["point"]) and e[k]["ci"][1] == pytest.approx(e[k]["point"])
    assert e["iqm"]["point"] == pytest.approx(0.7)
    assert e["std"] == 0.0
    assert s["probability_of_improvement"][0]["point"] == pytest.approx(1.0)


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


def test_unfinished_and_short_runs_are_used_and_flagged(tmp_path):
    write_run(tmp_path, "s0", [0.1, 0.5, 0.4, 0.6], seed=0)
    write_run(tmp_path, "s1", [0.2, 0.9], seed=1, finished=False)  # fewer evals, still running
    os.makedirs(tmp_path / "empty_run")
    (tmp_path / "empty_run" / "args.json").write_text(json.dumps({"env_id": "PandaSlide-v3", "seed": 5}))
    (tmp_path / "empty_run" / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n")
    s = summarize(tmp_path)
    e = s["envs"]["PandaSlide-v3"]["Baseline [HER]"]
    assert e["n_runs"] == 2 and e["n_unfinished"] == 1 and e["n_short"] == 1
    assert e["max_evals"] == 4 and e["budget"] == 4000
    assert e["mean"]["point"] == pytest.approx((0.6 + 0.9) / 2)  # the unfinished run's best counts
    assert [r["finished"] for r in e["runs"]] == [True, False]
    assert any("seed 1: unfinished" in n for n in s["notes"])
    assert any("no evaluation rows" in n for n in s["notes"])
    md = report.render_markdown(s)
    assert "2 (1 unfinished, 1 short)" in md


def test_eval_csv_partial_row_skipped_and_unsorted_rows(tmp_path):
    d = write_run(tmp_path, "r", [0.1])
    with open(os.path.join(d, "eval.csv"), "w") as f:
        f.write("global_step,success_rate,mean_return,mean_length\n3000,0.3,-30,50\n1000,0.1,-45,50\n2000,0.5,-20,50\n4000,")
    runs, _ = report.load_runs([str(tmp_path)])
    (run,) = runs
    assert run.steps.tolist() == [1000, 2000, 3000]
    assert run.best_success == 0.5 and run.last_success == 0.3 and run.last_return == -30


def test_learning_curve_interpolates_without_extrapolating(tmp_path):
    write_run(tmp_path, "a", [0.0, 1.0], steps=[0, 100], seed=0)
    write_run(tmp_path, "b", [0.5], steps=[50], seed=1)
    write_run(tmp_path, "c", [0.2, 0.4], steps=[0, 200], seed=2)
    runs, _ = report.load_runs([str(tmp_path)])
    grid = report.curve_grid(runs)
    assert grid.tolist() == [0, 50, 100, 200]
    mean, lo, hi, count = report.learning_curve(sorted(runs, key=lambda r: r.seed), grid, reps=100, seed=0)
    assert count.tolist() == [2, 3, 2, 1]
    assert mean[0] == pytest.approx((0.0 + 0.2) / 2)
    assert mean[1] == pytest.approx((0.5 + 0.5 + 0.25) / 3)
    assert mean[2] == pytest.approx((1.0 + 0.3) / 2)
    assert mean[3] == pytest.approx(0.4) and lo[3] == pytest.approx(0.4) and hi[3] == pytest.approx(0.4)
    assert np.all(lo <= mean + 1e-12) and np.all(mean <= hi + 1e-12)


# ----------------------------------------------------------------------------- CLI, files, README


def _populate(root):
    for env in ("PandaPush-v3", "PandaSlide-v3"):
        write_seeds(root, f"{env}/base", [0.2, 0.4, 0.6, 0.8], env_id=env)
        write_seeds(root, f"{env}/hierp", [0.7, 0.8, 0.85, 0.9], env_id=env, hier=True, ise="self-paced")


def test_cli_writes_report_summary_and_pngs(tmp_path, capsys):
    res = tmp_path / "results"
    _populate(res)
    out = tmp_path / "report"
    rc = report.main([str(res), "--out", str(out), "--reps", str(REPS), "--seed", "1"])
    assert rc == 0
    names = set(os.listdir(out))
    expected_png = {
        "curves_PandaPush-v3.png",
        "curves_PandaSlide-v3.png",
        "aggregate_intervals.png",
        "performance_profile.png",
        "probability_of_improvement.png",
    }
    assert expected_png | {"report.md", "summary.json"} <= names
    for name in expected_png:
        data = (out / name).read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads((out / "summary.json").read_text())
    assert s["protocol"]["metric"] == "best" and s["protocol"]["reps"] == REPS and s["protocol"]["seed"] == 1
    assert s["envs"]["PandaPush-v3"]["Baseline [HER]"]["mean"]["point"] == pytest.approx(0.5)
    assert s["probability_of_improvement"][0]["x"] == "HiER+ [HER]"
    prof = s["performance_profile"]["profiles"]["Baseline [HER]"]["point"]
    assert prof[0] == pytest.approx(1.0) and prof[-1] == pytest.approx(0.0)
    md = (out / "report.md").read_text()
    assert "## PandaPush-v3" in md and "## Aggregate across envs" in md and "## Probability of improvement" in md
    assert "| HiER+ [HER] | 4 | 3,000 | " in md
    assert "![PandaPush-v3 learning curves](curves_PandaPush-v3.png)" in md
    assert "## Against the paper" in md and "| 0.82 (Tab. 4) |" in md
    slide = s["paper_comparison"]["envs"]["PandaSlide-v3"]
    assert [r["config"] for r in slide["rows"]] == ["Baseline [HER]", "HiER+ [HER]"]
    assert slide["pairs"][0]["verdict"] == "agrees"  # ours 0.825 > 0.5, the paper's 0.82 > 0.37
    assert s["paper_comparison"]["paper"]["steps"] == 500_000
    assert "report:" in capsys.readouterr().out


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
    rc = report.main([str(res), "--out", str(out), "--reps", "50", "--readme", str(readme)])
    assert rc == 0
    data = readme.read_bytes()
    start, end = b"<!-- results:start -->", b"<!-- results:end -->"
    assert data.startswith(before[: before.index(start) + len(start)])
    assert data.endswith(after)
    block = data[data.index(start) + len(start) : data.index(end)].decode()
    assert "old table" not in block
    assert "### PandaSlide-v3" in block and "HiER+ [HER]" in block
    assert "### Against the paper" in block and "#### PandaSlide-v3" in block
    assert "](../out/rep/curves_PandaSlide-v3.png)" in block  # image links relative to the README
    assert "\n" not in block.replace("\r\n", "")  # README's CRLF line endings kept
    # running again is idempotent
    report.main([str(res), "--out", str(out), "--reps", "50", "--readme", str(readme)])
    assert readme.read_bytes() == data


def test_replace_between_markers_unit():
    text = "a\n<!-- results:start -->\nx\n<!-- results:end -->\nb"
    assert report.replace_between_markers(text, "NEW\n") == "a\n<!-- results:start -->\nNEW\n<!-- results:end -->\nb"
    with pytest.raises(report.ReportError):
        report.replace_between_markers("<!-- results:end --> <!-- results:start -->", "x")
    with pytest.raises(report.ReportError):
        report.replace_between_markers(text + text, "x")


def test_readme_missing_marker_errors_and_changes_nothing(tmp_path, capsys):
    res = tmp_path / "results"
    _populate(res)
    readme = tmp_path / "README.md"
    readme.write_text("# README\n<!-- results:start -->\nno end marker\n")
    out = tmp_path / "out"
    rc = report.main([str(res), "--out", str(out), "--reps", "50", "--readme", str(readme)])
    assert rc == 2
    assert "results:end" in capsys.readouterr().err
    assert readme.read_text() == "# README\n<!-- results:start -->\nno end marker\n"
    assert not out.exists()


def test_empty_and_missing_dirs_error(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "stray.txt").write_text("not a run")
    assert report.main([str(empty), "--out", str(tmp_path / "o1")]) == 2
    assert "no runs found" in capsys.readouterr().err
    assert report.main([str(tmp_path / "nope"), "--out", str(tmp_path / "o2")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "o1").exists()


def test_cli_subprocess_smoke(tmp_path):
    import subprocess

    res = tmp_path / "results"
    write_seeds(res, "b", [0.3, 0.5])
    out = tmp_path / "o"
    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, "benchmarks", "report.py"), str(res), "--out", str(out), "--reps", "20",
         "--metric", "last", "--no-plots", "--pair", "HiER vs Baseline [HER]"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["protocol"]["metric"] == "last"
    assert s["envs"]["PandaSlide-v3"]["Baseline [HER]"]["mean"]["point"] == pytest.approx(0.2)
    assert not any(n.endswith(".png") for n in os.listdir(out))
    bad = subprocess.run(
        [sys.executable, os.path.join(ROOT, "benchmarks", "report.py"), str(res), "--pair", "no-separator"],
        capture_output=True, text=True, timeout=120,
    )
    assert bad.returncode == 2 and "--pair expects" in bad.stderr


# ----------------------------------------------------------------------------- against the paper

PAPER_TXT = "/work/shared/paper/hier-paper.txt"


def test_paper_numbers_spot_checks():
    P = report.PAPER_RESULTS
    # Table 3 / 4 (Panda-Gym, SAC)
    assert P["PandaSlide-v3"]["Baseline [HER]"]["iqm"] == 0.37
    assert P["PandaSlide-v3"]["HiER [HER]"]["iqm"] == 0.81
    assert P["PandaSlide-v3"]["HiER+ [HER]"]["iqm"] == 0.82
    assert P["PandaPush-v3"]["HiER+ [HER]"]["iqm"] == 1.00
    assert P["PandaPickAndPlace-v3"]["HiER+ [HER]"] == {
        "mean": 0.69, "median": 0.74, "iqm": 0.71, "og": 0.31, "max": 0.90, "std": 0.14
    }
    assert P["PandaPush-v3"]["Baseline"]["iqm"] == 0.15 and P["PandaSlide-v3"]["HiER+ [HER & PER]"]["iqm"] == 0.85
    assert P["PandaSlide-v3"]["ISE [PER]"]["iqm"] == 0.44
    # Table 6 (Fetch; the paper's -v2 keyed by our -v4 ids)
    assert P["FetchPush-v4"]["HiER [HER]"]["iqm"] == 0.98 and P["FetchPush-v4"]["Baseline [HER]"]["iqm"] == 0.92
    assert P["FetchSlide-v4"]["HiER"]["iqm"] == 0.56 and P["FetchPickAndPlace-v4"]["HiER [HER]"]["iqm"] == 0.73
    assert "FetchPush-v2" not in P and report.PAPER_ENV_NAMES["FetchPush-v4"] == "FetchPush-v2"
    assert "FetchPush-v2" in report.PAPER_ENV_NOTES["FetchPush-v4"]
    # Table 7 (PointMaze): "rising from 0.69 to 0.89"
    assert P["PointMaze-S-v3"]["HiER [HER]"]["iqm"] == 0.89 and P["PointMaze-S-v3"]["Baseline [HER]"]["iqm"] == 0.69
    assert P["PointMaze-Wall-v3"]["Baseline"]["mean"] == 0.94
    # Table 9 (TD3 / DDPG, without HER as the authors ran them), the TD3 HiER+ Std cell is unreadable
    assert P["PandaPush-v3"]["TD3 HiER+"]["iqm"] == 0.94 and P["PandaPush-v3"]["TD3 Baseline"]["iqm"] == 0.36
    assert P["PandaSlide-v3"]["DDPG Baseline"]["iqm"] == 0.56 and P["PandaSlide-v3"]["DDPG HiER+"]["iqm"] == 0.68
    assert P["PandaPush-v3"]["TD3 HiER+"]["std"] is None and "TD3 HiER+ [HER]" not in P["PandaPush-v3"]
    assert report.PAPER_TABLE_OF["PandaSlide-v3"]["TD3 HiER+"] == "Tab. 9"
    assert report.PAPER_TABLE_OF["PandaSlide-v3"]["HiER [HER]"] == "Tab. 4"
    assert report.PAPER_STEPS == 500_000 and report.PAPER_SEEDS == 10


def test_paper_labels_are_report_labels_and_og_is_one_minus_mean():
    flags = [
        {"her": her, "per": per, "hier": hier, "ise": ise}
        for hier in (False, True) for ise in ("none", "self-paced") for her in (False, True) for per in (False, True)
    ]
    sixteen = {report.derive_label(f) for f in flags}
    for env in ("PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"):
        sac = {lbl for lbl, t in report.PAPER_TABLE_OF[env].items() if t == "Tab. 4"}
        assert sac == sixteen
        other = set(report.PAPER_RESULTS[env]) - sac
        assert other == {
            report.derive_label({"algo": a, "her": False, "hier": h, "ise": "self-paced" if h else "none"})
            for a in ("td3", "ddpg") for h in (False, True)
        }
    four = {"Baseline", "Baseline [HER]", "HiER", "HiER [HER]"}
    for env in ("FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4", "PointMaze-Wall-v3", "PointMaze-S-v3"):
        assert set(report.PAPER_RESULTS[env]) == four
    for env, by_label in report.PAPER_RESULTS.items():
        for label, col in by_label.items():
            assert set(col) == set(report.PAPER_COLUMNS)
            # success rates <= 1, so OG (target 1) = 1 - mean, up to the 2-decimal rounding
            assert col["og"] == pytest.approx(1 - col["mean"], abs=0.0101), (env, label)
            assert col["median"] <= col["max"] and col["iqm"] <= col["max"], (env, label)


@pytest.mark.skipif(not os.path.isfile(PAPER_TXT), reason="paper text not available")
def test_paper_numbers_match_the_paper_text():
    import re

    lines = open(PAPER_TXT, encoding="utf-8").read().splitlines()
    cell = re.compile(r"-?\d\.\d\d( -?\d\.\d\d)*")
    for title, table in (("TABLE 4.", "Tab. 4"), ("TABLE 6.", "Tab. 6"), ("TABLE 7.", "Tab. 7"), ("TABLE 9.", "Tab. 9")):
        start = next(i for i, line in enumerate(lines) if line.startswith(title))
        rows = report._PAPER_TABLES_RAW[table]["rows"]
        parsed = []
        for line in lines[start + 1 :]:
            cells = [c.strip() for c in line.split("\t") if cell.fullmatch(c.strip())]
            if len(cells) >= 6:
                parsed.append(tuple(tuple(float(x) for x in c.split()) for c in cells[:6]))
            if len(parsed) == len(rows):
                break
        for (label, ours), text in zip(rows.items(), parsed):
            if label == "TD3 HiER+":  # Std cell left out (a copy of TD3 Baseline's in the text)
                assert ours[:5] == text[:5] and ours[5] == (None, None, None)
            else:
                assert ours == text, (table, label)


def test_competition_ranks():
    assert report._competition_ranks({"a": 0.5, "b": 0.9, "c": 0.9, "d": 0.1}) == {"b": 1, "c": 1, "a": 3, "d": 4}


def _pc(s, env="PandaSlide-v3"):
    pc = s["paper_comparison"]["envs"][env]
    return pc, {r["config"]: r for r in pc["rows"]}, {(p["a"], p["b"]): p for p in pc["pairs"]}


def test_paper_ordering_agrees(tmp_path):
    # paper (PandaSlide-v3 IQM): HiER+ [HER] 0.82 > HiER [HER] 0.81 > Baseline [HER] 0.37; ours the same, CIs apart
    write_seeds(tmp_path, "b", [0.10, 0.12, 0.14, 0.16])
    write_seeds(tmp_path, "h", [0.50, 0.52, 0.54, 0.56], hier=True)
    write_seeds(tmp_path, "hp", [0.80, 0.82, 0.84, 0.86], hier=True, ise="self-paced")
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s)
    assert [(c, r["our_rank"], r["paper_rank"]) for c, r in rows.items()] == [
        ("Baseline [HER]", 3, 3), ("HiER [HER]", 2, 2), ("HiER+ [HER]", 1, 1)
    ]
    assert rows["HiER [HER]"]["paper_iqm"] == 0.81 and rows["HiER [HER]"]["paper_table"] == "Tab. 4"
    assert rows["HiER [HER]"]["iqm"]["point"] == pytest.approx(0.53)
    assert rows["HiER [HER]"]["n_runs"] == 4 and rows["HiER [HER]"]["budget"] == 3000
    assert len(pairs) == 3 and all(p["verdict"] == "agrees" and not p["tie_within_ci"] for p in pairs.values())
    assert (pc["n_agree"], pc["n_disagree"], pc["n_tie_within_ci"]) == (3, 0, 0)
    assert "3 agree, 0 disagree; 0 of the 3 are ties" in pc["sentence"]
    assert pc["sentence"].endswith("HiER+ [HER] > Baseline [HER]: agrees; HiER+ [HER] > HiER [HER]: agrees.")
    md = report.render_markdown(s)
    assert "## Against the paper" in md and "### PandaSlide-v3" in md.split("## Against the paper")[1]
    assert "| HiER [HER] | 4 | 3,000 | 0.530 [" in md and "| 0.81 (Tab. 4) | 2 | 2 |" in md
    assert "HiER [HER] > Baseline [HER]: agrees" in md


def test_paper_ordering_disagrees(tmp_path):
    write_seeds(tmp_path, "b", [0.80, 0.82, 0.84, 0.86])
    write_seeds(tmp_path, "h", [0.10, 0.12, 0.14, 0.16], hier=True)
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s)
    (p,) = pairs.values()
    assert (p["a"], p["b"]) == ("Baseline [HER]", "HiER [HER]")
    assert p["paper_order"] == -1 and p["our_order"] == 1
    assert p["verdict"] == "disagrees" and not p["agrees"] and not p["tie_within_ci"]
    assert rows["Baseline [HER]"]["our_rank"] == 1 and rows["Baseline [HER]"]["paper_rank"] == 2
    assert "0 agree, 1 disagrees; 0 of the 1 are ties" in pc["sentence"]
    assert "HiER [HER] > Baseline [HER]: disagrees." in pc["sentence"]  # paper's order, not resolved as a tie


def test_paper_ordering_tie_within_ci(tmp_path):
    # IQMs 0.50 vs 0.55 in the paper's order, but both CIs contain 0.5 (resamples of mostly 0.5)
    write_seeds(tmp_path, "b", [0.5, 0.5, 0.5, 0.6])
    write_seeds(tmp_path, "h", [0.5, 0.5, 0.6, 0.6], hier=True)
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s)
    (p,) = pairs.values()
    assert p["our_iqm"] == pytest.approx([0.5, 0.55])
    assert p["verdict"] == "agrees" and p["tie_within_ci"]
    b, h = rows["Baseline [HER]"]["iqm"]["ci"], rows["HiER [HER]"]["iqm"]["ci"]
    assert b[0] <= h[1] and h[0] <= b[1]
    assert pc["n_tie_within_ci"] == 1 and "1 of the 1 is a tie within our 95% CIs" in pc["sentence"]
    assert "HiER [HER] > Baseline [HER]: agrees (tie within CI)" in report.render_markdown(s)


def test_paper_tie_and_missing_labels_show_dash(tmp_path):
    # PandaPush-v3: the paper has HiER [HER] = HiER+ [HER] = 1.00; an ablation label and an env it never ran
    write_seeds(tmp_path, "h", [0.90, 0.92, 0.94, 0.96], env_id="PandaPush-v3", hier=True)
    write_seeds(tmp_path, "hp", [0.20, 0.22, 0.24, 0.26], env_id="PandaPush-v3", hier=True, ise="self-paced")
    write_seeds(tmp_path, "abl", [0.5, 0.6], env_id="PandaPush-v3", hier=True, ise="control",
                config="HiER+ [HER] [ise=control]")
    write_seeds(tmp_path, "reach", [0.5, 0.6], env_id="PandaReach-v3")
    s = summarize(tmp_path)
    pc, rows, pairs = _pc(s, "PandaPush-v3")
    abl = rows["HiER+ [HER] [ise=control]"]
    assert abl["paper_iqm"] is None and abl["our_rank"] is None and abl["paper_rank"] is None
    (p,) = pairs.values()
    assert p["verdict"] == "paper tie" and p["paper_order"] == 0 and not p["tie_within_ci"]
    assert rows["HiER [HER]"]["paper_rank"] == rows["HiER+ [HER]"]["paper_rank"] == 1
    assert "HiER [HER] = HiER+ [HER]: paper tie, ours resolved HiER [HER] > HiER+ [HER]" in pc["sentence"]
    reach, rrows, rpairs = _pc(s, "PandaReach-v3")
    assert rpairs == {} and reach["paper_env"] is None and rrows["Baseline [HER]"]["paper_iqm"] is None
    assert "reports no numbers for PandaReach-v3" in reach["sentence"]
    md = report.render_markdown(s)
    assert "| HiER+ [HER] [ise=control] | 2 | 3,000 | 0.550 [0.500, 0.600] | - | - | - |" in md
    assert "| Baseline [HER] | 2 | 3,000 | 0.550 [0.500, 0.600] | - | - | - |" in md


def test_paper_comparison_algorithms_separate_and_run_py_labels(tmp_path):
    # run.py's config.json says "HiER+" for a td3_hier.py run too (the table9 preset): the report names it "TD3 HiER+"
    write_seeds(tmp_path, "sac_b", [0.10, 0.12, 0.14, 0.16], config="Baseline [HER]")
    write_seeds(tmp_path, "td3_b", [0.30, 0.32], algo="td3", her=False, config="Baseline")
    write_seeds(tmp_path, "td3_h", [0.60, 0.62], algo="td3", her=False, hier=True, ise="self-paced", config="HiER+")
    write_seeds(tmp_path, "ddpg_h", [0.7], algo="ddpg", her=False, hier=True, ise="self-paced")
    s = summarize(tmp_path)
    assert s["configs_order"] == ["Baseline [HER]", "TD3 Baseline", "TD3 HiER+", "DDPG HiER+"]
    assert s["envs"]["PandaSlide-v3"]["Baseline [HER]"]["n_runs"] == 4  # not pooled with the TD3 runs
    pc, rows, pairs = _pc(s)
    assert list(pairs) == [("TD3 Baseline", "TD3 HiER+")]  # one algorithm at a time
    assert pairs[("TD3 Baseline", "TD3 HiER+")]["verdict"] == "agrees"
    assert rows["TD3 HiER+"]["paper_iqm"] == 0.54 and rows["TD3 HiER+"]["paper_table"] == "Tab. 9"
    assert rows["Baseline [HER]"]["our_rank"] == 1 and rows["Baseline [HER]"]["paper_rank"] == 1  # alone in SAC
    assert rows["DDPG HiER+"]["our_rank"] == 1 and rows["DDPG HiER+"]["paper_iqm"] == 0.68
    assert report.config_label({"config": "TD3 HiER+", "algo": "td3"}) == "TD3 HiER+"


def test_paper_caveat_budget_and_seeds(tmp_path):
    write_seeds(tmp_path, "b", [0.2, 0.4], env_id="FetchPush-v4")
    write_run(tmp_path, "h/s0", [0.0, 0.9, 0.8, 0.7], env_id="FetchPush-v4", hier=True, seed=0)
    pc, _, _ = _pc(summarize(tmp_path), "FetchPush-v4")
    assert pc["caveat"].startswith(  # scored at the matched budget (3,000: the Baseline's runs end there)
        "Caveat: our budget is 3,000 steps (0.6% of the paper's 500,000) and our seeds are 1-2 per config"
        " (the paper's: 10)"
    )
    assert pc["paper_env"] == "FetchPush-v2" and "FetchPush-v2" in pc["note"]
    assert "Note: the paper ran FetchPush-v2" in report.render_markdown(summarize(tmp_path))
    pcl, _, _ = _pc(summarize(tmp_path, metric="last"), "FetchPush-v4")
    assert "Our score here is the last evaluation success rate, the paper's the best." in pcl["caveat"]

    full = tmp_path / "full"
    for seed in range(10):
        write_run(full, f"b/s{seed}", [0.1, 0.2 + seed / 100], steps=[250_000, 500_000], env_id="FetchPush-v4", seed=seed)
    pcf, rows, _ = _pc(summarize(full, reps=20), "FetchPush-v4")
    assert rows["Baseline [HER]"]["budget"] == 500_000 and rows["Baseline [HER]"]["n_runs"] == 10
    assert pcf["caveat"] == "Caveat: our budget (500,000 steps) and seeds (10) match the paper's."


def test_matched_budget_cuts_every_run_at_the_shortest(tmp_path):
    # Baseline finished 4 evals and peaked late; HiER is halfway (2 evals). At 2000 steps the Baseline's best is 0.1.
    write_run(tmp_path, "b/s0", [0.0, 0.1, 0.2, 0.6], seed=0)
    write_run(tmp_path, "b/s1", [0.1, 0.1, 0.3, 0.7], seed=1)
    write_run(tmp_path, "h/s0", [0.2, 0.4], seed=0, hier=True, finished=False)
    write_run(tmp_path, "h/s1", [0.3, 0.5], seed=1, hier=True, finished=False)
    s = summarize(tmp_path)
    full, m = s["envs"]["PandaSlide-v3"], s["matched"]["PandaSlide-v3"]
    assert full["Baseline [HER]"]["mean"]["point"] == pytest.approx(0.65) and full["Baseline [HER]"]["budget"] == 4000
    assert m["budget"] == 2000
    mb, mh = m["entries"]["Baseline [HER]"], m["entries"]["HiER [HER]"]
    assert mb["budget"] == mh["budget"] == 2000
    assert mb["mean"]["point"] == pytest.approx(0.1) and mb["mean_last_success"] == pytest.approx(0.1)
    assert mh["mean"]["point"] == pytest.approx(0.45)
    assert [r["n_evals"] for r in mb["runs"]] == [2, 2]
    # the paper's order (HiER > Baseline) holds at equal steps, though the full-budget table says otherwise
    pc, rows, pairs = _pc(s)
    assert pc["matched_budget"] == 2000
    assert rows["Baseline [HER]"]["budget"] == 2000 and rows["Baseline [HER]"]["iqm"]["point"] == pytest.approx(0.1)
    assert pairs[("Baseline [HER]", "HiER [HER]")]["verdict"] == "agrees"
    assert pc["sentence"].startswith("On PandaSlide-v3 at the matched budget of 2,000 steps, our IQM order")
    assert pc["caveat"].startswith("Caveat: our budget is 2,000 steps (0.4% of the paper's 500,000)")
    notes = [n for n in s["notes"] if "unfinished" in n]
    assert len(notes) == 2  # the matched pass adds no second copy
    md = report.render_markdown(s)
    section = md.split("## PandaSlide-v3")[1].split("## Aggregate")[0]
    assert "At the matched budget of 2,000 steps (the largest step that a run of every config of PandaSlide-v3" in section
    assert "| Baseline [HER] | 2 | 2,000 | 0.100 [" in section and "| Baseline [HER] | 2 | 4,000 | 0.650 [" in section
    assert "Scored at the matched budget of 2,000 steps." in md.split("## Against the paper")[1]


def test_no_matched_table_when_budgets_are_equal(tmp_path):
    write_seeds(tmp_path, "b", [0.2, 0.4])
    write_seeds(tmp_path, "h", [0.5, 0.6], hier=True)
    s = summarize(tmp_path)
    assert s["matched"] == {}
    pc, _, _ = _pc(s)
    assert pc["matched_budget"] is None and pc["sentence"].startswith("On PandaSlide-v3, our IQM order")
    assert "matched budget of" not in report.render_markdown(s)


def test_one_run_per_config_is_not_called_resolved(tmp_path):
    write_run(tmp_path, "b", [0.1, 0.2])
    write_run(tmp_path, "h", [0.3, 0.6], hier=True)
    write_run(tmp_path, "hp", [0.3, 0.5], hier=True, ise="self-paced")
    pc, _, pairs = _pc(summarize(tmp_path))
    assert all(p["one_run"] and not p["tie_within_ci"] for p in pairs.values())  # degenerate CIs never overlap
    assert pc["n_one_run"] == 3
    assert "0 of the 3 are ties within our 95% CIs (not resolved by our seeds); 3 more rest on one run of a config" in pc["sentence"]
    assert "HiER+ [HER] > Baseline [HER]: agrees (one run: not resolved)" in pc["sentence"]
    assert "HiER+ [HER] > HiER [HER]: disagrees (one run: not resolved)" in pc["sentence"]
    write_run(tmp_path, "b2", [0.1, 0.3], seed=1)
    write_run(tmp_path, "h2", [0.2, 0.5], seed=1, hier=True)
    _, _, pairs = _pc(summarize(tmp_path))
    assert not pairs[("Baseline [HER]", "HiER [HER]")]["one_run"] and pairs[("Baseline [HER]", "HiER+ [HER]")]["one_run"]


def test_matched_budget_leaves_out_a_run_that_has_just_started(tmp_path):
    # seed 2 of the Baseline has one evaluation: it must not drag the matched budget down to 1000 steps
    write_run(tmp_path, "b/s0", [0.0, 0.1, 0.2, 0.6], seed=0)
    write_run(tmp_path, "b/s1", [0.1, 0.1, 0.3, 0.7], seed=1)
    write_run(tmp_path, "b/s2", [0.9], seed=2, finished=False)
    write_run(tmp_path, "h/s0", [0.2, 0.4, 0.5], seed=0, hier=True, finished=False)
    s = summarize(tmp_path)
    m = s["matched"]["PandaSlide-v3"]
    assert m["budget"] == 3000 and m["n_left_out"] == 1
    assert m["entries"]["Baseline [HER]"]["seeds"] == [0, 1] and m["entries"]["Baseline [HER]"]["mean"]["point"] == pytest.approx(0.25)
    assert m["entries"]["HiER [HER]"]["mean"]["point"] == pytest.approx(0.5)
    assert s["envs"]["PandaSlide-v3"]["Baseline [HER]"]["n_runs"] == 3  # the full table keeps it
    assert "PandaSlide-v3 / Baseline [HER] seed 2: left out of the matched-budget table (1,000 of 3,000 steps)" in s["notes"]
    assert "and 1 shorter run(s), see the notes" in report.render_markdown(s)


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
    side = report.side_by_side([("authors' code", str(a)), ("ours", str(ours))], reps=REPS, seed=0)
    (base, plus) = side["entries"]
    assert (base["config"], base["budget"], plus["config"], plus["budget"]) == ("Baseline [HER]", 3000, "HiER+ [HER]", 3000)
    assert base["left_out"] == ["authors' code: short (evaluated up to 1,000)"]
    ref, mine = base["rows"]["authors' code"], base["rows"]["ours"]
    assert ref["n_runs"] == mine["n_runs"] == 2 and "agrees" not in ref
    assert ref["best"]["point"] == pytest.approx(0.85) and mine["best"]["point"] == pytest.approx(0.85)  # IQM of 2 = mean
    assert ref["auc"]["point"] == pytest.approx((1.6 / 3 + 1.9 / 3) / 2)
    assert mine["auc"]["point"] == pytest.approx((1.7 / 3 + 1.7 / 3) / 2)  # the 4th evaluation is past the budget
    assert mine["agrees"] is True
    assert list(plus["rows"]) == ["ours"]  # no authors' run of it: no verdict
    md = report.render_side_by_side(side)
    assert "| PandaPush-v3 | Baseline [HER] | authors' code | 2 | 3,000 | 0.850 [" in md and "| reference |" in md
    assert "| agrees |" in md and "| HiER+ [HER] | ours | 1 | 3,000 |" in md
    far = tmp_path / "far"
    write_export(far, "r1", [0.0, 0.0, 0.0])
    write_export(far, "r2", [0.0, 0.05, 0.0])
    row = report.side_by_side([("authors' code", str(a)), ("far", str(far))], reps=REPS, seed=0)["entries"][0]
    assert row["rows"]["far"]["agrees"] is False and "| differs |" in report.render_side_by_side(
        report.side_by_side([("authors' code", str(a)), ("far", str(far))], reps=REPS, seed=0))
