"""Watch a trained policy: `--resume <checkpoint.pt> --eval-only` runs deterministic c = 1 episodes of the checkpoint's
policy and prints the success rate, writing nothing into the run folder, without its lock (a run training there goes
on); with --capture-video, one mp4 per episode under <run dir>/videos/eval-only-<step>/."""
import importlib.util
import os

import pytest
import torch
from conftest import TINY, run_script
from test_run_folder import hold_lock

pytestmark = pytest.mark.slow  # real scripts on real envs


def snapshot(run_dir):
    """(size, mtime) of every file under the run folder."""
    return {os.path.join(root, f): (os.stat(os.path.join(root, f)).st_size, os.stat(os.path.join(root, f)).st_mtime_ns)
            for root, _, files in os.walk(run_dir) for f in files}


@pytest.fixture
def trained(agent, tmp_path):
    proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaReach-v3", "--hier", "--checkpoint-freq", "100"],
                               tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir


def test_eval_only_prints_the_success_rate_and_writes_nothing(agent, trained, tmp_path):
    ckpt = os.path.join(trained, "checkpoint.pt")
    step = torch.load(ckpt, weights_only=True)["global_step"]
    with hold_lock(trained):  # as a run still training in that folder holds it
        before = snapshot(trained)
        proc, other = run_script(agent, ["--resume", ckpt, "--eval-only", "--eval-episodes", "3"], tmp_path,
                                 run_name="other")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"eval-only: {ckpt} (global_step={step}), 3 episodes at c = 1: success_rate=" in proc.stdout, proc.stdout
    assert "mean_return=" in proc.stdout and "mean_length=" in proc.stdout
    assert snapshot(trained) == before  # no args.json, eval.csv, events, checkpoint or summary written
    assert not os.path.exists(other)


def test_eval_only_capture_video(agent, trained, tmp_path):
    ckpt = os.path.join(trained, "checkpoint.pt")
    proc, _ = run_script(agent, ["--resume", ckpt, "--eval-only", "--eval-episodes", "2", "--capture-video"], tmp_path)
    if importlib.util.find_spec("moviepy") is None:
        assert proc.returncode == 1 and "--capture-video needs moviepy (pip install moviepy)" in proc.stderr
        return
    assert proc.returncode == 0, proc.stderr[-3000:]
    step = torch.load(ckpt, weights_only=True)["global_step"]
    videos = os.path.join(trained, "videos", f"eval-only-{step}")
    assert len([f for f in os.listdir(videos) if f.endswith(".mp4")]) == 2
