"""benchmarks/run.py: config labels, presets, commands, resume logic and the worker pool (on fake scripts)."""

import io
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import textwrap
import time

import pandas as pd
import pytest
from conftest import SLOW_SCRIPT

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import run  # noqa: E402

PAPER_FLAGS = {
    "Baseline": "--no-her --no-per --no-hier --ise none",
    "Baseline [HER]": "--her --no-per --no-hier --ise none",
    "Baseline [PER]": "--no-her --per --no-hier --ise none",
    "Baseline [HER & PER]": "--her --per --no-hier --ise none",
    "HiER": "--no-her --no-per --hier --ise none",
    "HiER [HER]": "--her --no-per --hier --ise none",
    "HiER [PER]": "--no-her --per --hier --ise none",
    "HiER [HER & PER]": "--her --per --hier --ise none",
    "ISE": "--no-her --no-per --no-hier --ise self-paced",
    "ISE [HER]": "--her --no-per --no-hier --ise self-paced",
    "ISE [PER]": "--no-her --per --no-hier --ise self-paced",
    "ISE [HER & PER]": "--her --per --no-hier --ise self-paced",
    "HiER+": "--no-her --no-per --hier --ise self-paced",
    "HiER+ [HER]": "--her --no-per --hier --ise self-paced",
    "HiER+ [PER]": "--no-her --per --hier --ise self-paced",
    "HiER+ [HER & PER]": "--her --per --hier --ise self-paced",
}


@pytest.mark.parametrize("label", sorted(PAPER_FLAGS))
def test_paper_labels_give_exact_flags(label):
    cfg = run.parse_config(label)
    assert cfg.flags == PAPER_FLAGS[label].split()
    assert cfg.label == label  # the paper's names are already canonical


def test_all16_is_the_paper_table():
    assert run.ALL16 == list(PAPER_FLAGS)
    assert len({run.parse_config(c).slug for c in run.ALL16}) == 16


@pytest.mark.parametrize(
    "label,canonical",
    [
        ("hier+ [per & her]", "HiER+ [HER & PER]"),
        ("  HiER+[HER&PER] ", "HiER+ [HER & PER]"),
        ("BASELINE [her, per]", "Baseline [HER & PER]"),
        ("HiER [lambda=predefined]", "HiER"),
        ("HiER [lambda=fix -20]", "HiER [lambda=fix]"),
        ("HiER [lambda=FIX -30.0]", "HiER [lambda=fix -30]"),
        ("HiER+ [HER] [xi=fix 0.5]", "HiER+ [HER]"),
        ("HiER+ [HER] [xi=fix]", "HiER+ [HER]"),
        ("HiER+ [HER & PER] [xi=fix 0.5]", "HiER+ [HER & PER] [xi=fix]"),
        ("HiER+ [HER & PER] [xi=prioritized]", "HiER+ [HER & PER]"),
        ("HiER+ [HER] [ise=self-paced]", "HiER+ [HER]"),
        ("HiER [hier-ama-m=0] [lambda=ama]", "HiER [lambda=ama, hier-ama-m=0]"),
        ("HiER+ [HER] [ise=control, xi=fix 0.25, lambda=ama]", "HiER+ [HER] [lambda=ama, xi=fix 0.25, ise=control]"),
    ],
)
def test_labels_are_canonicalised(label, canonical):
    cfg = run.parse_config(label)
    assert cfg.label == canonical
    assert run.parse_config(canonical) == cfg


@pytest.mark.parametrize(
    "label,tail",
    [
        ("HiER [lambda=ama]", "--hier-lambda-mode ama"),
        ("HiER [lambda=ama, hier-ama-m=0]", "--hier-lambda-mode ama --hier-ama-m 0"),
        ("HiER [lambda=fix]", "--hier-lambda-mode fix"),
        ("HiER [lambda=fix -30]", "--hier-lambda-mode fix --hier-lambda-fix=-30"),
        ("HiER+ [HER] [xi=fix 0.25]", "--hier-xi-mode fix --hier-xi 0.25"),
        ("HiER+ [HER] [xi=prioritized]", "--hier-xi-mode prioritized"),
        ("HiER [HER & PER] [xi=fix]", "--hier-xi-mode fix"),
        ("HiER [autotune=true]", "--autotune"),
        ("HiER [her-strategy=future, her-k=8]", "--her-k 8 --her-strategy future"),
    ],
)
def test_ablation_labels(label, tail):
    flags = run.parse_config(label).flags
    assert flags[5:] == tail.split()
    assert flags[:2] == ["--no-her", "--no-per"] or "HER" in label


def test_ise_option_sets_the_mode():
    assert run.parse_config("HiER+ [HER] [ise=control]").flags == "--her --no-per --hier --ise control".split()
    assert run.parse_config("ISE [ise=control-adaptive]").flags[-2:] == ["--ise", "control-adaptive"]
    assert run.parse_config("HiER+ [HER] [ise=control]").slug == "hierplus_her_ise-control"
    assert run.parse_config("HiER+ [HER] [xi=fix 0.25]").slug == "hierplus_her_xi-fix-0.25"


@pytest.mark.parametrize(
    "label",
    [
        "Foo",
        "HiER++",
        "HiER [HER",
        "Baseline []",
        "Baseline [HER & HER]",
        "Baseline [HER] [PER]",
        "Baseline [DQN]",
        "Baseline [lambda=ama]",
        "ISE [xi=fix]",
        "HiER [ise=control]",
        "Baseline [ise=control]",
        "ISE [ise=bogus]",
        "HiER [lambda=ama -5]",
        "HiER [lambda=bogus]",
        "HiER [xi=fix 2]",
        "HiER [xi=fix abc]",
        "HiER [HER, lambda=ama]",
        "HiER [lambda=ama] [lambda=fix]",
        "HiER [her=1]",
        "HiER [no-her=true]",
        "HiER [env-id=X]",
        "HiER [seed=3]",
        "HiER [Bad_Key=1]",
        "HiER [hier-ama-m=]",
        "HiER [hier-ama-m=1 2]",
    ],
)
def test_bad_labels_are_rejected(label):
    with pytest.raises(ValueError):
        run.parse_config(label)


def test_every_preset_label_parses_and_slugs_are_safe():
    for pre in run.PRESETS.values():
        for label in pre["configs"]:
            slug = run.parse_config(label).slug
            assert slug and all(ch.isalnum() or ch in "._-" for ch in slug), slug


PRESET_COUNTS = {
    "table3": 90,
    "table4": 480,
    "table6": 120,
    "table7": 80,
    "table8": 160,
    "table9": 120,
    "fig13-14": 40,
    "fig15": 40,
    "smoke": 2,
}


@pytest.mark.parametrize("name", sorted(PRESET_COUNTS))
def test_presets_expand_to_the_paper_grids(name, tmp_path):
    _, args = run.parse_args(["--preset", name, "--results", str(tmp_path)])
    runs = run.grid_from_args(args)
    assert len(runs) == PRESET_COUNTS[name]
    assert len({r.name for r in runs}) == len(runs)
    if name != "smoke":
        assert {r.seed for r in runs} == set(range(1, 11))
        for r in runs:
            c = r.command
            assert c[c.index("--total-timesteps") + 1] == "500000"
            assert c[c.index("--eval-freq") + 1] == "10000" and c[c.index("--eval-episodes") + 1] == "100"


def test_preset_contents(tmp_path):
    pre = run.PRESETS
    assert pre["table4"]["env_ids"] == ["PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"]
    assert pre["table3"]["configs"] == ["Baseline [HER]", "HiER [HER]", "HiER+ [HER]"]
    assert pre["table6"]["env_ids"] == ["FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4"]
    assert pre["table6"]["configs"] == pre["table7"]["configs"] == ["Baseline", "Baseline [HER]", "HiER", "HiER [HER]"]
    assert pre["table7"]["env_ids"] == ["PointMaze-Wall-v3", "PointMaze-S-v3"]
    for r in run.grid_from_args(run.parse_args(["--preset", "table6", "--results", str(tmp_path)])[1]):
        her = r.command[r.command.index("--her-strategy") + 1] if "--her-strategy" in r.command else None
        assert her == ("final_valid" if r.env_id == "FetchSlide-v4" else None), r.name  # the authors' FetchSlide rows
    assert pre["table9"]["scripts"] == ["td3_hier.py", "ddpg_hier.py"]
    t9 = [run.parse_config(c) for c in pre["table9"]["configs"]]  # the authors' TD3 / DDPG runs had no HER
    assert [c.label for c in t9] == ["Baseline", "HiER+"] and not any(c.her or c.per for c in t9)
    t8 = {run.parse_config(c) for c in pre["table8"]["configs"]}
    assert {(c.her, c.hier, c.flags[4]) for c in t8} == {
        (her, hier, m) for her in (False, True) for hier in (False, True) for m in run.ISE_MODES
    }
    assert not any(c.per for c in t8)
    smoke = run.grid_from_args(run.parse_args(["--preset", "smoke", "--results", str(tmp_path)])[1])
    assert {r.env_id for r in smoke} == {"PandaPush-v3"} and {r.seed for r in smoke} == {1}
    assert smoke[0].command[smoke[0].command.index("--total-timesteps") + 1] == "2000"


def test_cli_overrides_the_preset_and_orders_seed_major(tmp_path):
    _, args = run.parse_args(
        [
            "--preset",
            "table4",
            "--results",
            str(tmp_path),
            "--seeds",
            "3",
            "4",
            "--total-timesteps",
            "5e3",
            "--env-ids",
            "PandaSlide-v3",
        ]
    )
    runs = run.grid_from_args(args)
    assert len(runs) == 32
    assert [r.seed for r in runs] == [3] * 16 + [4] * 16
    assert all(r.command[r.command.index("--total-timesteps") + 1] == "5000" for r in runs)


def test_extra_may_not_set_runner_flags(tmp_path, capsys):
    for extra in ["--seed 3", "--runs-dir x", "--no-her", "--total-timesteps=10", "--resume x"]:
        with pytest.raises(SystemExit) as exited:
            run.main(["--preset", "smoke", "--results", str(tmp_path), "--dry-run", f"--extra={extra}"])
        assert exited.value.code == 2  # argparse's usage error
        flag = extra.split()[0].split("=")[0]
        message = f"error: --extra may not set {flag}: the label, the runner or its own flag sets it"
        assert message in capsys.readouterr().err


def test_print_commands_parse_back_to_the_run_and_write_nothing(tmp_path, capsys):
    results = tmp_path / "res"
    argv = shlex.split("--env-ids PandaSlide-v3 --configs 'HiER+ [HER]' Baseline --seeds 7 --total-timesteps 3000")
    argv += shlex.split("--eval-freq 1000 --eval-episodes 5 --checkpoint-freq 1000 --python /usr/bin/python3")
    argv += ["--results", str(results), "--extra", "--learning-starts 500 --buffer-size '100 000'", "--print-commands"]
    rc = run.main(argv)
    assert rc == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert not results.exists()  # a print: no run folder, no config.json
    grid = run.grid_from_args(run.parse_args(argv)[1])
    for line, expected in zip(lines, grid):
        # each line is run.py for its run alone: parsed back, the same run with the same script command
        words = shlex.split(line)
        assert words[:2] == [sys.executable, os.path.join(ROOT, "benchmarks", "run.py")]
        assert "--print-commands" not in words
        [again] = run.grid_from_args(run.parse_args(words[2:])[1])
        assert again == expected
    name = "sac_hier__PandaSlide-v3__hierplus_her__s7"
    assert grid[0].name == name and grid[0].command[-4:] == ("--learning-starts", "500", "--buffer-size", "100 000")
    assert grid[0].command[:2] == ("/usr/bin/python3", os.path.join(ROOT, "sac_hier.py"))

    # a finished run is left out; a checkpointed one is printed (its command resumes it where it starts)
    (results / name).mkdir(parents=True)
    (results / name / "summary.json").write_text("{}")
    other = results / "sac_hier__PandaSlide-v3__baseline__s7"
    other.mkdir()
    (other / "checkpoint.pt").write_text("x")
    before = sorted(str(p) for p in results.rglob("*"))
    run.main(argv)
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 1
    [again] = run.grid_from_args(run.parse_args(shlex.split(lines[0])[2:])[1])
    assert again.name == other.name and again.state() == "resume"
    assert sorted(str(p) for p in results.rglob("*")) == before  # still nothing written
    assert captured.err == ""


FAKE_RUN = """import json, os, sys
argv = sys.argv[1:]
run_dir = os.path.join(argv[argv.index("--runs-dir") + 1], argv[argv.index("--run-name") + 1])
os.makedirs(run_dir, exist_ok=True)
print("global_step=10", flush=True)
open(os.path.join(run_dir, "summary.json"), "w").write("{}")
"""


def test_a_printed_command_prepares_and_runs_its_run_where_it_starts(tmp_path, capsys):
    """The printed line, run: config.json with this machine, the script's output in stdout.log, summary.json."""
    (tmp_path / "fake.py").write_text(FAKE_RUN)
    argv = ["--scripts", "fake.py", "--script-dir", str(tmp_path), "--env-ids", "E-v0", "--configs", "HiER+ [HER]",
            "--seeds", "2", "--total-timesteps", "100", "--results", str(tmp_path / "res"), "--print-commands"]
    assert run.main(argv) == 0
    [line] = capsys.readouterr().out.splitlines()
    assert not (tmp_path / "res").exists()
    proc = subprocess.run(shlex.split(line), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    [one] = run.grid_from_args(run.parse_args(argv)[1])
    assert one.state() == "done" and "global_step=10" in open(os.path.join(one.run_dir, "stdout.log")).read()
    config = json.load(open(os.path.join(one.run_dir, "config.json")))
    assert config["config"] == "HiER+ [HER]" and config["seed"] == 2 and len(config["machines"]) == 1
    assert run.main(argv) == 0 and capsys.readouterr().out == ""  # finished: no line any more


def test_relative_results_become_absolute(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run.main(["--preset", "smoke", "--results", "rel", "--print-commands", "--dry-run"])
    for line in capsys.readouterr().out.splitlines():
        argv = shlex.split(line)
        assert os.path.isabs(argv[0]) and os.path.isabs(argv[1])
        assert argv[argv.index("--results") + 1] == str(tmp_path / "rel")
        assert os.path.isabs(argv[argv.index("--scripts") + 1])
    assert not (tmp_path / "rel").exists()  # --dry-run writes nothing


def test_skip_resume_fresh_states(tmp_path, capsys):
    argv = [
        "--env-ids",
        "PandaPush-v3",
        "--configs",
        "Baseline",
        "--seeds",
        "1",
        "2",
        "3",
        "4",
        "--results",
        str(tmp_path),
    ]
    runs = run.grid_from_args(run.parse_args(argv)[1])
    done, resume, partial, untouched = runs
    os.makedirs(done.run_dir)
    for f in ("summary.json", "checkpoint.pt", "eval.csv"):
        open(os.path.join(done.run_dir, f), "w").close()
    os.makedirs(resume.run_dir)
    for f in ("checkpoint.pt", "eval.csv"):
        open(os.path.join(resume.run_dir, f), "w").close()
    os.makedirs(partial.run_dir)
    open(os.path.join(partial.run_dir, "eval.csv"), "w").close()
    assert [r.state() for r in runs] == ["done", "resume", "fresh", "fresh"]
    assert resume.argv("resume")[-2:] == ["--resume", os.path.join(resume.run_dir, "checkpoint.pt")]
    assert "--resume" not in partial.argv("fresh")

    assert run.main(argv + ["--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["skip", done.name]
    assert out[1].split()[:2] == ["resume", resume.name]
    assert out[2].split() == ["run", partial.name] and out[3].split() == ["run", untouched.name]
    assert "4 runs: 2 to run, 1 to resume, 1 finished" in out[4]
    assert not os.path.exists(untouched.run_dir)


def test_a_run_cut_by_stop_at_goes_on_with_a_later_stop_at(tmp_path):
    """summary.json at global_step 1000 is done for --stop-at 1000 and resumes its last checkpoint for --stop-at 2000
    (the PointMaze side by side: runs stopped at 1e5 went on to 2e5)."""
    argv = ["--env-ids", "PandaPush-v3", "--configs", "Baseline", "--seeds", "1", "--results", str(tmp_path)]
    cut = run.grid_from_args(run.parse_args(argv + ["--extra", "--stop-at 1000"])[1])[0]
    os.makedirs(cut.run_dir)
    open(os.path.join(cut.run_dir, "checkpoint.pt"), "w").close()
    with open(os.path.join(cut.run_dir, "summary.json"), "w") as f:
        json.dump({"global_step": 1000, "best_success_rate": 0.5}, f)
    later = run.grid_from_args(run.parse_args(argv + ["--extra", "--stop-at 2000"])[1])[0]
    assert (cut.state(), later.state()) == ("done", "resume")
    assert (run.steps_done(cut), run.steps_done(later)) == (1000, 0)  # no stdout.log yet: nothing of the 2nd part
    assert later.argv("resume")[-2:] == ["--resume", cut.checkpoint]
    full = run.grid_from_args(run.parse_args(argv)[1])[0]  # the schedules' 5e5 steps
    assert full.state() == "resume"


FAKE = textwrap.dedent("""
    import json, os, sys, time
    argv = sys.argv[1:]
    get = lambda f: argv[argv.index(f) + 1] if f in argv else None
    run_dir = os.path.join(get("--runs-dir"), get("--run-name"))
    os.makedirs(run_dir, exist_ok=True)
    print("fake run", get("--seed"), flush=True)
    with open(os.path.join(run_dir, "eval.csv"), "w") as f:
        f.write("global_step,success_rate,mean_return,mean_length\\n100,0.5,-30.0,50.0\\n")
    # wait (at most 60 s) until a second run has started: with 2 workers it comes at once, with 1 never
    started = os.path.join(os.path.dirname(os.path.abspath(get("--runs-dir"))), "started")
    os.makedirs(started, exist_ok=True)
    open(os.path.join(started, get("--run-name")), "w").close()
    deadline = time.time() + 60
    while len(os.listdir(started)) < 2 and time.time() < deadline:
        time.sleep(0.05)
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump({"best_success_rate": 0.5, "argv": argv, "omp": os.environ.get("OMP_NUM_THREADS"),
                   "mkl": os.environ.get("MKL_NUM_THREADS"), "runs_started": len(os.listdir(started))}, f)
""")
FAIL = "import sys\nprint('something broke: line A')\nprint('Traceback: boom', file=sys.stderr)\nsys.exit(3)\n"


@pytest.mark.slow
def test_worker_pool_on_fake_scripts(tmp_path, capsys):
    (tmp_path / "good.py").write_text(FAKE)
    (tmp_path / "bad.py").write_text(FAIL)
    results = tmp_path / "res"
    argv = [
        "--scripts",
        "good.py",
        "bad.py",
        "--script-dir",
        str(tmp_path),
        "--env-ids",
        "E-v0",
        "--configs",
        "Baseline [HER]",
        "HiER+ [HER]",
        "--seeds",
        "1",
        "2",
        "--total-timesteps",
        "100",
        "--eval-freq",
        "100",
        "--eval-episodes",
        "1",
        "--workers",
        "2",
        "--results",
        str(results),
    ]
    assert run.main(argv) == 1
    out = capsys.readouterr().out
    good = sorted(p.name for p in results.iterdir() if p.name.startswith("good__"))
    assert good == [
        "good__E-v0__baseline_her__s1",
        "good__E-v0__baseline_her__s2",
        "good__E-v0__hierplus_her__s1",
        "good__E-v0__hierplus_her__s2",
    ]
    for name in good:
        summary = json.load(open(results / name / "summary.json"))
        assert summary["omp"] == "1" and summary["mkl"] == "1"
        assert summary["runs_started"] >= 2  # two workers: no run finished before a second one started
        argv_seen = summary["argv"]
        assert argv_seen[argv_seen.index("--run-name") + 1] == name and "--threads" in argv_seen
        assert "--resume" not in argv_seen
        assert (results / name / "stdout.log").read_text().startswith("fake run")
        cfg = json.load(open(results / name / "config.json"))
        assert cfg["config"] in ("Baseline [HER]", "HiER+ [HER]") and cfg["script"] == "good.py"
        assert cfg["command"][1] == str(tmp_path / "good.py")
    assert out.count("] done   good__") == 4 and "best success 0.50" in out
    assert out.count("] FAILED bad__") == 4
    assert "4 finished, 4 failed, 0 skipped" in out
    assert out.count("exit code 3; last lines of") == 4 and "Traceback: boom" in out
    assert "something broke: line A" in out

    # second pass: the finished runs are skipped, a checkpointed one resumes, the failed ones run again
    ckpt = results / "good__E-v0__hierplus_her__s2" / "checkpoint.pt"
    os.remove(results / "good__E-v0__hierplus_her__s2" / "summary.json")
    ckpt.write_text("x")
    (tmp_path / "bad.py").write_text(FAKE)
    assert run.main(argv) == 0
    out = capsys.readouterr().out
    assert "8 runs in" in out and "4 to run, 1 to resume, 3 finished (skipped)" in out
    assert "5 finished, 0 failed, 3 skipped" in out
    summary = json.load(open(ckpt.parent / "summary.json"))
    assert summary["argv"][-2:] == ["--resume", str(ckpt)]
    log = (ckpt.parent / "stdout.log").read_text()
    assert log.startswith("fake run") and "resumed from" in log and log.count("fake run") == 2


def one_run(tmp_path, script):
    return (
        f"--scripts {script} --script-dir {tmp_path} --env-ids E-v0 --configs Baseline --results {tmp_path}/res".split()
    )


@pytest.mark.slow
def test_exit_zero_without_summary_is_a_failure(tmp_path, capsys):
    (tmp_path / "nosummary.py").write_text("print('ok')\n")
    assert run.main(one_run(tmp_path, "nosummary.py")) == 1 and "no summary.json" in capsys.readouterr().out


def test_missing_script_is_an_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exited:
        run.main(one_run(tmp_path, "nope.py"))
    assert exited.value.code == 2
    assert f"error: missing script(s): {tmp_path / 'nope.py'}" in capsys.readouterr().err
    assert not (tmp_path / "res").exists()  # refused before anything ran


@pytest.mark.slow
def test_ctrl_c_terminates_children_which_checkpoint(tmp_path):
    (tmp_path / "slow.py").write_text(SLOW_SCRIPT)
    results = tmp_path / "res"
    cmd = [
        sys.executable,
        os.path.join(ROOT, "benchmarks", "run.py"),
        "--scripts",
        "slow.py",
        "--script-dir",
        str(tmp_path),
        "--env-ids",
        "E-v0",
        "--configs",
        "Baseline",
        "HiER",
        "ISE",
        "--seeds",
        "1",
        "--workers",
        "2",
        "--results",
        str(results),
        "--term-timeout",
        "10",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = [results / f"slow__E-v0__{c}__s1" / "started" for c in ("baseline", "hier")]
    deadline = time.time() + 60  # generous: the machine may be loaded by other runs
    while not all(p.exists() for p in started) and time.time() < deadline:
        time.sleep(0.05)
    assert all(p.exists() for p in started)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, (out, err)
    assert "sending SIGTERM to 2 running run(s)" in err
    for p in started:
        assert (p.parent / "checkpoint.pt").read_text() == "saved"
    assert not (results / "slow__E-v0__ise__s1").exists()  # the queued run never started
    # the rerun resumes the checkpointed runs
    dry = subprocess.run(cmd + ["--dry-run"], capture_output=True, text=True, timeout=30)
    assert "3 runs: 1 to run, 2 to resume, 0 finished" in dry.stdout


def test_list_presets(capsys):
    assert run.main(["--list-presets"]) == 0
    out = capsys.readouterr().out
    for name, n in PRESET_COUNTS.items():
        assert f"{name:9s} {n:4d} runs" in out


@pytest.mark.slow
def test_export_copies_what_describes_the_runs_with_machine_free_paths(tmp_path, capsys, monkeypatch):
    results = tmp_path / "res"
    argv = ["--env-ids", "PandaPush-v3", "--configs", "Baseline", "HiER", "ISE", "--seeds", "1",
            "--total-timesteps", "3000", "--results", str(results)]
    done, under_way, absent = run.grid_from_args(run.parse_args(argv)[1])
    for r in (done, under_way):
        run.write_config(r)
        args = {"runs_dir": str(results), "run_name": r.name, "resume": os.path.join(r.run_dir, "checkpoint.pt")}
        (results / r.name / "args.json").write_text(json.dumps(args))
        (results / r.name / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n"
                                                   "1000,0.0,-50.0,50.0\n2000,0.5,-30.0,40.0\n")
        for junk in ("checkpoint.pt", "stdout.log", "run.lock", "events.out.tfevents.1.vm.2.0"):
            (results / r.name / junk).write_text("x")
    (results / done.name / "summary.json").write_text('{"best_success_rate": 0.5}')
    monkeypatch.chdir(tmp_path)
    assert run.main(argv + ["--export", "out/runs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"exported {done.name}: last evaluation at global_step 2000, finished",
                     f"exported {under_way.name}: last evaluation at global_step 2000, under way",
                     "2 of 3 runs exported to out/runs"]
    out = tmp_path / "out" / "runs"
    assert sorted(os.listdir(out)) == sorted([done.name, under_way.name])
    assert sorted(os.listdir(out / done.name)) == ["args.json", "config.json", "eval.csv", "scalars.csv",
                                                   "summary.json"]
    assert sorted(os.listdir(out / under_way.name)) == ["args.json", "config.json", "eval.csv", "scalars.csv"]
    scalars = pd.read_csv(out / done.name / "scalars.csv")  # an unreadable events file: the steps, no values
    assert scalars.global_step.tolist() == [1000, 2000] and scalars.drop(columns="global_step").isna().all().all()
    for r in (done, under_way):
        text = {f: (out / r.name / f).read_text() for f in os.listdir(out / r.name)}
        assert text["eval.csv"] == (results / r.name / "eval.csv").read_text()
        assert str(tmp_path) not in "".join(text.values()) and ROOT not in "".join(text.values())
        cfg, old = json.loads(text["config.json"]), json.load(open(results / r.name / "config.json"))
        assert cfg["command"][:2] == ["python", "sac_hier.py"]
        assert cfg["command"][cfg["command"].index("--runs-dir") + 1] == "out/runs"
        assert cfg["command"][2:] == [c if c != str(results) else "out/runs" for c in old["command"][2:]]
        assert cfg["commits"] == old["commits"] and cfg["config"] == old["config"]
        args = json.loads(text["args.json"])
        assert args == {"runs_dir": "out/runs", "run_name": r.name, "resume": f"out/runs/{r.name}/checkpoint.pt"}
        for value in (*cfg["command"], *args.values()):
            assert not os.path.isabs(value), value
    assert not os.path.exists(absent.run_dir)  # export runs nothing
    again = argv[:-1] + ["out/runs", "--export", "out/again"]  # an export of an export (runs copied back)
    assert run.main(again) == 0
    cfg = json.loads((tmp_path / "out" / "again" / done.name / "config.json").read_text())
    assert cfg["command"][:2] == ["python", "sac_hier.py"]
    capsys.readouterr()
    assert run.main(argv[:-1] + ["out/runs", "--dry-run"]) == 0  # the copies' --runs-dir moved, their flags did not
    assert "another command" not in capsys.readouterr().err
    assert run.main(argv[:-1] + ["out/runs", "--dry-run", "--eval-freq", "500"]) == 0
    assert capsys.readouterr().err.count("was set up with another command") == 2
    # a run started again from step 0 (its checkpoint lost) does not replace the longer copy exported before
    (results / under_way.name / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n")
    capsys.readouterr()
    assert run.main(argv + ["--export", "out/runs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:] == [f"kept {under_way.name} in out/runs: it has 2 evaluations (to global_step 2000), the run 0",
                         "1 of 3 runs exported to out/runs"]
    assert (out / under_way.name / "eval.csv").read_text().endswith("2000,0.5,-30.0,40.0\n")
    # a run just started (no evaluation yet, no copy in dest) is not exported: every exported eval.csv has a row
    run.write_config(absent)
    (results / absent.name / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n")
    capsys.readouterr()
    assert run.main(argv + ["--export", "out/runs"]) == 0
    assert f"skipped {absent.name}: no evaluation yet" in capsys.readouterr().out.splitlines()
    assert not (out / absent.name).exists()


@pytest.mark.slow
def test_config_records_the_machine_of_each_launch(tmp_path, monkeypatch):
    """config.json's machines: the CPU, its cores and the run interpreter's versions, a new entry only when they
    change between launches (a run resumed on another machine or packages)."""
    import importlib.metadata

    argv = ["--env-ids", "PandaPush-v3", "--configs", "Baseline", "--seeds", "1", "--results", str(tmp_path)]
    (r,) = run.grid_from_args(run.parse_args(argv)[1])
    run.write_config(r)
    run.write_config(r)  # a resume on the same machine adds nothing
    (entry,) = json.load(open(os.path.join(r.run_dir, "config.json")))["machines"]
    assert entry["cores"] >= 1 and entry["cpu"]
    assert entry["packages"]["numpy"] == importlib.metadata.version("numpy")
    assert entry["packages"]["torch"] == importlib.metadata.version("torch")
    assert list(entry["packages"]) == list(run.PACKAGES)
    monkeypatch.setattr(run, "PACKAGES", ("numpy", "no-such-package"))
    run.write_config(r)  # other packages: a second entry; one the interpreter lacks is null
    machines = json.load(open(os.path.join(r.run_dir, "config.json")))["machines"]
    assert machines[0] == entry and machines[1]["packages"] == {"numpy": entry["packages"]["numpy"],
                                                                 "no-such-package": None}
    assert run.machine(str(tmp_path / "no-python"))["packages"] == {"numpy": None, "no-such-package": None}


STEPS = textwrap.dedent("""
    import json, os, sys, time
    argv = sys.argv[1:]
    run_dir = os.path.join(argv[argv.index("--runs-dir") + 1], argv[argv.index("--run-name") + 1])
    print("global_step=50 episodes=1", flush=True)
    time.sleep(1.0)
    print("global_step=100 episodes=2", flush=True)
    open(os.path.join(run_dir, "summary.json"), "w").write("{}")
""")


def test_progress_counts_a_run_cut_by_stop_at_to_its_cut(tmp_path):
    argv = ["--env-ids", "PandaPush-v3", "--configs", "HiER", "--seeds", "1", "2", "--total-timesteps", "5e5",
            "--results", str(tmp_path)]
    cut = run.grid_from_args(run.parse_args(argv + ["--extra", "--stop-at 100000"])[1])
    assert run.Progress(cut, io.StringIO()).total == 200_000  # ETA and share of the steps the runs will make
    assert run.Progress(run.grid_from_args(run.parse_args(argv)[1]), io.StringIO()).total == 1_000_000


@pytest.mark.slow
def test_progress_line_counts_runs_and_env_steps(tmp_path):
    (tmp_path / "steps.py").write_text(STEPS)
    argv = ["--scripts", "steps.py", "--script-dir", str(tmp_path), "--env-ids", "E-v0", "--configs", "Baseline",
            "HiER", "ISE", "--seeds", "1", "--total-timesteps", "100", "--results", str(tmp_path / "res")]
    runs = run.grid_from_args(run.parse_args(argv)[1])
    out = io.StringIO()
    failed, elsewhere, interrupted = run.run_pool(runs, 2, out=out, progress_every=0.3)
    assert (failed, elsewhere, interrupted) == ([], [], False)
    lines = [line for line in out.getvalue().splitlines() if line.startswith("progress: ")]
    # while the first two run: 50 steps each printed, the third not started
    assert any(line.startswith("progress: 0 finished, 2 running, 1 left, 0 failed; 100 of 300 env steps (33 %), ")
               for line in lines), lines
    assert lines[-1].startswith("progress: 3 finished, 0 running, 0 left, 0 failed; 300 of 300 env steps (100 %), ")
    assert re.search(r"\d+ steps/s, ETA (\?|\d+:\d\d:\d\d)$", lines[1]), lines
    assert len(lines) < 20  # at most one line per --progress-every seconds, off a terminal
