"""The README's results block and docs/fidelity.md's side-by-side block are what benchmarks/report.py makes from the
committed runs, and those runs exist."""

import glob
import itertools
import json
import os
import re
import shlex
import subprocess
import sys

import pytest
from conftest import ROOT, load_benchmark

pytest.importorskip("rliable", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")
pytest.importorskip("matplotlib", reason="benchmark deps not installed: pip install -r benchmarks/requirements.txt")

report = load_benchmark("report")
RUNS = os.path.join("benchmarks", "results", "table3")  # the Table 3 grid (docs/reproducing.md)
START, END = report.START_MARKER, report.END_MARKER
# the --side-by-side sources of the report command in docs/fidelity.md ("Side by side with the authors' code")
SIDE_BY_SIDE = ["authors' code=benchmarks/results/authors", "ours=benchmarks/results/ab-authors-actor",
                "ours=benchmarks/results/table3",
                "ours with CleanRL's actor=benchmarks/results/paper-protocol",
                "ours before the protocol defaults=benchmarks/results/runs/push"]


def results_block(path, start=START, end=END):
    text = open(path).read()
    assert text.count(start) == 1 and text.count(end) == 1, f"{path}: one pair of {start} markers expected"
    block = text[text.index(start) + len(start) : text.index(end)]
    # image links depend on where the README lies relative to the figures; --no-plots drops them
    return [line for line in block.splitlines() if line.strip() and not line.startswith("![")]


def test_committed_runs_have_eval_and_args():
    run_dirs = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(ROOT, RUNS, "**", "eval.csv"), recursive=True))
    assert run_dirs, f"no committed runs under {RUNS}"
    for d in run_dirs:
        args = json.load(open(os.path.join(d, "args.json")))
        assert {"env_id", "seed", "total_timesteps"} <= set(args), d
        assert os.path.basename(d).endswith(f"__s{args['seed']}"), d
        lines = open(os.path.join(d, "eval.csv")).read().split()
        assert len(lines) >= 2, f"{d}: eval.csv has no evaluations"


def test_committed_grid_runs_name_their_commit_and_no_machine_path():
    for path in glob.glob(os.path.join(ROOT, RUNS, "*", "config.json")):
        config = json.load(open(path))
        assert config["commits"] and all(len(c.split()[0]) == 40 for c in config["commits"]), path
        assert not [a for a in config["command"] if os.path.isabs(a)], path
        assert not os.path.isabs(json.load(open(os.path.join(os.path.dirname(path), "args.json")))["runs_dir"]), path


# a path under a machine's home, work or mount folders, not inside a longer word or a relative path
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:work|root|home|Users|mnt|scratch|opt|data)/")


def test_no_committed_file_holds_a_machine_path():
    try:
        files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    found = []
    for name in files.splitlines():
        if name == "tests/test_committed_results.py":  # MACHINE_PATH itself
            continue
        try:
            text = open(os.path.join(ROOT, name), encoding="utf-8").read()
        except (UnicodeDecodeError, IsADirectoryError):  # figures; a submodule
            continue
        found += [f"{name}: {m.group(0)}" for m in MACHINE_PATH.finditer(text)]
    assert not found, found


def test_side_by_side_sources_are_the_ones_docs_quote():
    text = open(os.path.join(ROOT, "docs", "fidelity.md")).read()
    command = text[text.index("python benchmarks/report.py") :].split("```")[0]
    assert "--readme README.md docs/fidelity.md" in command and "--side-by-side" in command
    quoted = command.split('"')[1::2]  # the double-quoted NAME=DIR arguments
    assert quoted == SIDE_BY_SIDE, "the sources in docs/fidelity.md's report command and SIDE_BY_SIDE differ"


@pytest.mark.slow
def test_readme_results_block_is_the_report_of_committed_runs(tmp_path):
    readme, fidelity = tmp_path / "README.md", tmp_path / "docs" / "fidelity.md"
    fidelity.parent.mkdir()
    readme.write_text(open(os.path.join(ROOT, "README.md")).read())
    fidelity.write_text(open(os.path.join(ROOT, "docs", "fidelity.md")).read())
    out = tmp_path / "out"
    cmd = [sys.executable, "benchmarks/report.py", RUNS, "--out", str(out), "--readme", str(readme), str(fidelity),
           "--no-plots", "--side-by-side", *SIDE_BY_SIDE]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    rerun = ("rerun python benchmarks/report.py benchmarks/results/table3 --out benchmarks/results/report "
             "--readme README.md docs/fidelity.md --side-by-side ... (docs/reproducing.md, the Table 3 grid)")
    assert results_block(readme) == results_block(os.path.join(ROOT, "README.md")), f"README block is stale: {rerun}"
    side = (report.SIDE_START, report.SIDE_END)
    assert results_block(fidelity, *side) == results_block(os.path.join(ROOT, "docs", "fidelity.md"), *side), (
        f"docs/fidelity.md side-by-side block is stale: {rerun}")
    committed = os.path.join(ROOT, "benchmarks", "results", "report", "summary.json")
    strict = json.load(open(committed), parse_constant=lambda c: pytest.fail(f"{c} in {committed}: not strict JSON"))
    assert strict == json.load(open(out / "summary.json")), f"{committed} is stale: {rerun}"


# the PandaSlide-v3 HiER [HER] experiment (docs/fidelity.md, its last sections): three arms of runs to 1e5 steps
# (STUDY), then runs of ours and of the authors' code to 5e5 (LONG holds ours s4; the rest are the Table 3 grid's
# and benchmarks/results/authors')
STUDY = os.path.join("benchmarks", "results", "fidelity-slide-hier")
LONG = os.path.join("benchmarks", "results", "fidelity-slide-hier-5e5")
ARMS = {"authors": "authors' code", "ours": "ours", "ours-as-authors": "ours as authors"}


def study_command(study=STUDY):
    """The report.py command docs/fidelity.md gives for ``study`` (its first argument: a folder under it)."""
    text = open(os.path.join(ROOT, "docs", "fidelity.md")).read()
    command = text[text.index(f"python benchmarks/report.py {study}/") :].split("```")[0]
    return shlex.split(command.replace("\\\n", " "))[1:]


def side_sources(argv):
    """The NAME=DIR arguments of report.py's --side-by-side in ``argv``, as (NAME, DIR)."""
    after = argv[argv.index("--side-by-side") + 1 :]
    return [tuple(a.split("=", 1)) for a in itertools.takewhile(lambda a: not a.startswith("--"), after)]


def test_study_runs_name_their_code_seed_and_patch():
    for arm in ARMS:
        for path in glob.glob(os.path.join(ROOT, STUDY, arm, "*", "config.json")):
            config, d = json.load(open(path)), os.path.dirname(path)
            assert (config["config"], config["env_id"]) == ("HiER [HER]", "PandaSlide-v3"), path
            assert isinstance(config["seed"], int), path
            steps = [int(line.split(",")[0]) for line in open(os.path.join(d, "eval.csv")).read().split()[1:]]
            assert steps == list(range(10_000, 100_001, 10_000))[: len(steps)] and steps, path  # cut at 1e5
            if arm == "authors":
                assert "493a387" in config["code"] and os.path.isfile(os.path.join(d, "config.yaml")), path
                continue
            assert len(config["commits"][-1].split()[0]) == 40, path
            patched = arm == "ours-as-authors"
            assert config["commits"][-1].endswith(" (modified)") == patched == (config.get("patch") == "patch.diff")
            if patched:  # the run's own diff is the arm's patch
                assert open(os.path.join(d, "patch.diff")).read() == open(os.path.join(ROOT, STUDY, arm,
                                                                                       "patch.diff")).read(), path


# the side by side studies of the paths other than SAC on panda-gym (docs/fidelity.md, its first table): each
# arm's runs to the study's cut (1e5 steps; 2e5 where a run of the authors' stayed below 0.1 at 1e5) with the T = 5e5
# schedules, every one naming its code, commit and seed
PATH_STUDIES = {"fidelity-td3-push-hierplus": ("HiER+", "PandaPush-v3", "td3_hier.py", 100_000),
                "fidelity-fetch-push-hier": ("HiER [HER]", "FetchPush-v4", "sac_hier.py", 100_000),
                "fidelity-maze-s-hier": ("HiER [HER]", "PointMaze-S-v3", "sac_hier.py", 200_000)}


@pytest.mark.parametrize("study", [s for s in PATH_STUDIES if os.path.isdir(os.path.join(ROOT, "benchmarks",
                                                                                      "results", s))])
def test_path_study_runs_name_their_code_commit_and_seed(study):
    config_name, env_id, script, cut = PATH_STUDIES[study]
    paths = glob.glob(os.path.join(ROOT, "benchmarks", "results", study, "*", "*", "config.json"))
    assert {"authors", "ours"} <= {os.path.basename(os.path.dirname(os.path.dirname(p))) for p in paths}
    # the label report.py scores each run under (config.json and args.json, as it reads them): one for both codes
    study_dir = os.path.join(ROOT, "benchmarks", "results", study)
    run_labels = set(report.load_runs([study_dir], need="config.json")[0].config)
    for path in paths:
        config, d = json.load(open(path)), os.path.dirname(path)
        assert (config["config"], config["env_id"]) == (config_name, env_id), path
        assert isinstance(config["seed"], int), path
        rows = open(os.path.join(d, "eval.csv")).read().split()[1:]
        steps = [int(line.split(",")[0]) for line in rows]
        assert steps[-1] in (100_000, cut) and steps == list(range(10_000, steps[-1] + 1, 10_000)), path  # each
        # evaluation, to the cut (a study that went on to 2e5 holds the runs not yet extended at 1e5)
        assert all(0.0 <= float(line.split(",")[1]) <= 1.0 for line in rows), path
        if os.path.basename(os.path.dirname(d)) == "authors":
            assert "493a387" in config["code"] and os.path.isfile(os.path.join(d, "config.yaml")), path
            continue
        assert config["script"] == script, path
        assert all(len(commit.split()[0]) == 40 for commit in config["commits"]), path
        # the command that made it stops at its last row; args.json keeps the first start's --stop-at (a cut run
        # goes on with a later one)
        command = config["command"]
        assert int(command[command.index("--stop-at") + 1]) == steps[-1], path
        assert json.load(open(os.path.join(d, "args.json")))["stop_at"] in (100_000, steps[-1]), path
    assert len(run_labels) == 1, run_labels


# verdict in docs/fidelity.md; the arms whose 4 runs are in (a diagnostic arm of ours joins when its 4th run is)
FINISHED_PATH_STUDIES = {"fidelity-td3-push-hierplus": ("authors", "ours"),
                         "fidelity-fetch-push-hier": ("authors", "ours", "ours-before"),
                         "fidelity-maze-s-hier": ("authors", "ours")}


@pytest.mark.parametrize("study", FINISHED_PATH_STUDIES)
def test_finished_path_study_has_four_runs_with_scalars_per_arm(study):
    for arm in FINISHED_PATH_STUDIES[study]:
        runs = glob.glob(os.path.join(ROOT, "benchmarks", "results", study, arm, "*", "eval.csv"))
        assert len(runs) >= 4, (study, arm, runs)
        assert all(open(r).read().split()[-1].startswith(f"{PATH_STUDIES[study][3]},") for r in runs), (study, arm)
        assert all(os.path.isfile(os.path.join(os.path.dirname(r), "scalars.csv")) for r in runs), (study, arm)
    assert f"<!-- {study}:start -->" in open(os.path.join(ROOT, "docs", "fidelity.md")).read()


def test_study_command_reads_the_three_arms():
    assert [(name, f"{STUDY}/{arm}") for arm, name in ARMS.items()] == side_sources(study_command())[:3]


def test_long_study_reads_four_runs_of_each_code_to_5e5():
    sources = side_sources(study_command(LONG))
    runs = {name: [] for name, _ in sources}
    for name, folder in sources:
        runs[name] += [os.path.dirname(p) for p in glob.glob(os.path.join(ROOT, folder, "**", "config.json"),
                                                             recursive=True)]
    assert list(runs) == ["authors' code", "ours"] and all(len(r) >= 4 for r in runs.values()), runs
    finished = {name: 0 for name in runs}
    for name, d in [(name, d) for name, dirs in runs.items() for d in dirs]:
        config = json.load(open(os.path.join(d, "config.json")))
        assert (config["config"], config["env_id"]) == ("HiER [HER]", "PandaSlide-v3"), d
        steps = [int(line.split(",")[0]) for line in open(os.path.join(d, "eval.csv")).read().split()[1:]]
        assert steps == list(range(10_000, 500_001, 10_000))[: len(steps)] and steps, d  # the schedules of 5e5
        finished[name] += steps[-1] == 500_000
        if name == "authors' code":  # unpatched but for resume.patch, which leaves the learning code alone
            assert config["code"].endswith("493a387 with benchmarks/results/authors/resume.patch"), d
            assert os.path.isfile(os.path.join(d, "config.yaml")), d
            continue
        assert json.load(open(os.path.join(d, "args.json")))["total_timesteps"] == 500_000, d
        assert len(config["commits"][-1].split()[0]) == 40 and not config["commits"][-1].endswith(" (modified)"), d
    assert finished == {"authors' code": 3, "ours": 4}, finished  # the verdict's 3 against 4 at 5e5


@pytest.mark.slow
@pytest.mark.parametrize("study", [STUDY, LONG])
def test_study_block_is_the_report_of_committed_runs(tmp_path, study):
    committed = os.path.join(ROOT, "docs", "fidelity.md")
    fidelity = tmp_path / "fidelity.md"
    fidelity.write_text(open(committed).read())
    argv = study_command(study)
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    argv[argv.index("--readme") + 1] = str(fidelity)
    subprocess.run([sys.executable, *argv, "--no-plots"], cwd=ROOT, check=True, capture_output=True, text=True)
    name = argv[argv.index("--side-block") + 1]
    block = (f"<!-- {name}:start -->", f"<!-- {name}:end -->")
    assert results_block(fidelity, *block) == results_block(committed, *block), (
        f"docs/fidelity.md's {name} block is stale: rerun its report.py command")
    text = open(committed).read()
    figures = re.findall(r"^!\[.*\]\((\S+\.png)\)$", text[text.index(block[0]) : text.index(block[1])], re.M)
    assert figures and all(os.path.getsize(os.path.join(ROOT, "docs", f)) > 1000 for f in figures), figures
