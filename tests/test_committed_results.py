"""The README's results block and docs/fidelity.md's side-by-side block are what benchmarks/report.py makes from the
committed runs, and those runs exist."""

import glob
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


# the PandaSlide-v3 HiER [HER] experiment to 1e5 steps (docs/fidelity.md, its last section): three arms of runs
STUDY = os.path.join("benchmarks", "results", "fidelity-slide-hier")
ARMS = {"authors": "authors' code", "ours": "ours", "ours-as-authors": "ours as authors"}


def study_command():
    """The report.py command docs/fidelity.md gives for the study, as an argument list."""
    text = open(os.path.join(ROOT, "docs", "fidelity.md")).read()
    command = text[text.index("python benchmarks/report.py benchmarks/results/fidelity-slide-hier") :].split("```")[0]
    return shlex.split(command.replace("\\\n", " "))[1:]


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


def test_study_command_reads_the_three_arms():
    argv = study_command()
    sources = [argv[i + 1] for i, a in enumerate(argv) if a == "--side-by-side"]
    assert sources and [f"{name}={STUDY}/{arm}" for arm, name in ARMS.items()] == argv[argv.index(sources[0]):][:3]


@pytest.mark.slow
def test_study_block_is_the_report_of_committed_runs(tmp_path):
    fidelity = tmp_path / "fidelity.md"
    fidelity.write_text(open(os.path.join(ROOT, "docs", "fidelity.md")).read())
    argv = study_command()
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    argv[argv.index("--readme") + 1] = str(fidelity)
    subprocess.run([sys.executable, *argv, "--no-plots"], cwd=ROOT, check=True, capture_output=True, text=True)
    block = ("<!-- fidelity-slide-hier:start -->", "<!-- fidelity-slide-hier:end -->")
    assert results_block(fidelity, *block) == results_block(os.path.join(ROOT, "docs", "fidelity.md"), *block), (
        "docs/fidelity.md's fidelity-slide-hier block is stale: rerun its report.py command")
    figures = [os.path.join(ROOT, STUDY, "report", f) for f in ("side_by_side_PandaSlide-v3_HiER_HER.png",
                                                              "side_by_side_scalars_PandaSlide-v3_HiER_HER.png")]
    assert all(os.path.getsize(f) > 1000 for f in figures), figures
