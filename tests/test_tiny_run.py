"""The fast tier's end-to-end run: each script trains HiER+ with HER and PER for a few hundred steps on PandaPush,
evaluates, checkpoints, and writes eval.csv, args.json and a strict-JSON summary.json."""
import json
import os
import re
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, TINY, read_eval, run_script


def test_tiny_run(agent, tmp_path):
    args = TINY + ["--env-id", "PandaPush-v3", "--hier", "--per", "--ise", "self-paced", "--checkpoint-freq", "100",
                   "--progress-bar"]  # forced on, though stderr is not a terminal here
    proc, run_dir = run_script(agent, args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "300/300" in proc.stderr and "step/s" in proc.stderr  # the bar: steps, SPS, ETA
    assert "eval/success_rate=" in proc.stderr.split("150/300")[-1]  # the last eval success, once there is one
    assert "global_step=300 " in proc.stdout  # the log lines stay
    assert [r[0] for r in read_eval(run_dir)] == ["global_step", "150", "300"]
    assert "argv[" not in proc.stdout + proc.stderr  # pybullet's start-up noise is quieted
    summary = json.loads(open(os.path.join(run_dir, "summary.json")).read(), parse_constant=lambda c: 1 / 0)
    assert summary["global_step"] == 300 and 0.0 <= summary["best_success_rate"] <= 1.0
    ckpt = os.path.join(run_dir, "checkpoint.pt")
    assert torch.load(ckpt, weights_only=True)["global_step"] == 300  # the run's last state, written at its end
    assert proc.stdout.startswith(f"run folder: {run_dir}\n")  # where it writes, first
    assert proc.stdout.endswith(f"finished at global_step=300: eval.csv, summary.json, checkpoint.pt and the "
                                f"TensorBoard events are in {run_dir}\nevaluate its last policy with:\n"
                                f"  python {os.path.join(ROOT, agent)} --eval-only --resume {ckpt}\n")
    with open(os.path.join(run_dir, "run.lock")) as f:  # no pid that reads as a live process
        assert re.match(r"free: pid \d+ finished this run at global_step=300; ", f.read())


def test_eval_freq_beyond_the_budget_evaluates_at_the_end(agent, tmp_path):
    proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaPush-v3", "--eval-freq", "1000", "--no-progress-bar"],
                               tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "step/s" not in proc.stderr and "global_step=300 " in proc.stdout  # forced off: no bar, the log lines
    assert [r[0] for r in read_eval(run_dir)] == ["global_step", "300"]
    summary = json.loads(open(os.path.join(run_dir, "summary.json")).read(), parse_constant=lambda c: 1 / 0)
    assert summary["best_success_rate"] == summary["last_success_rate"] == float(read_eval(run_dir)[1][1])


@pytest.mark.slow
def test_stop_at_cuts_the_run_and_keeps_its_schedules(agent, tmp_path):
    flags = TINY + ["--env-id", "PandaPush-v3", "--hier", "--seed", "2"]
    (tmp_path / "full").mkdir()
    (tmp_path / "cut").mkdir()
    full, full_dir = run_script(agent, flags, tmp_path / "full")
    cut, cut_dir = run_script(agent, flags + ["--stop-at", "200"], tmp_path / "cut")
    assert full.returncode == cut.returncode == 0, cut.stderr[-3000:]
    rows = read_eval(cut_dir)
    assert [r[0] for r in rows] == ["global_step", "150", "200"]  # the evaluations, then one at the stop
    assert rows[1] == read_eval(full_dir)[1]  # the same run up to the stop
    summary = json.loads(open(os.path.join(cut_dir, "summary.json")).read(), parse_constant=lambda c: 1 / 0)
    assert summary["global_step"] == 200
    lam = [line for line in cut.stdout.splitlines() if line.startswith("global_step=200 ")]
    assert "hier/lambda=-16.6667" in lam[0]  # Eq. 2 over T = 300 (z_sat 0.8): -50 + 40 * 200 / 240


def test_unwritable_runs_dir_is_a_clear_error(agent, tmp_path):
    (tmp_path / "file").write_text("not a folder")
    cmd = [sys.executable, os.path.join(ROOT, agent), *TINY, "--env-id", "PandaPush-v3", "--runs-dir", "file/runs"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert proc.returncode == 1 and "error: --runs-dir 'file/runs'" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
