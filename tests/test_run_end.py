"""The end of a run: whatever --checkpoint-freq, its last state is checkpoint.pt, and the command it prints at its
end evaluates it; a finished run is not resumed; a run cut by --stop-at goes on bit for bit from its last periodic
checkpoint, or, with none, from its end."""
import os
import re
import shlex

import pytest
import torch
from conftest import TINY, read_eval, run_script
from test_eval_only import snapshot

pytestmark = pytest.mark.slow  # real scripts on real envs

REACH = TINY + ["--env-id", "PandaReach-v3", "--hier"]  # the default --checkpoint-freq, 5e4: none before the end


def test_a_short_run_ends_with_its_checkpoint_and_the_command_that_evaluates_it(tmp_path):
    proc, run_dir = run_script("sac_hier.py", REACH, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = os.path.join(run_dir, "checkpoint.pt")
    saved = torch.load(ckpt, weights_only=True)
    assert saved["global_step"] == 300 and saved["eval_rows"] == [[int(r[0]), *map(float, r[1:])]
                                                                  for r in read_eval(run_dir)[1:]]
    command = proc.stdout.splitlines()[-1].strip()  # the last line: the command, to paste
    assert command.endswith(f"--eval-only --resume {ckpt}")
    argv = shlex.split(command)[2:] + ["--eval-episodes", "2"]
    before = snapshot(run_dir)
    evaluated, _ = run_script("sac_hier.py", argv, tmp_path, run_name="unused")
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    assert f"eval-only: {ckpt} (global_step=300), 2 episodes at c = 1: success_rate=" in evaluated.stdout
    assert snapshot(run_dir) == before

    again, _ = run_script("sac_hier.py", ["--resume", ckpt], tmp_path, run_name="unused")  # nothing left to train
    assert again.returncode == 1, again.stderr[-2000:]
    assert "its run finished at global_step=300, nothing to train" in again.stderr
    assert "--eval-only" in again.stderr and "Traceback" not in again.stderr
    assert snapshot(run_dir) == before  # refused before anything in the folder changed


def test_a_run_cut_inside_an_episode_goes_on_with_a_new_one(tmp_path):
    """A Fetch task ends an episode only at its time limit without --success-ends-episode (panda-gym's own rule ends
    one on success), so FetchReach's episodes are 50 steps here: --stop-at 220 cuts one at 20 steps."""
    flags = TINY + ["--env-id", "FetchReach-v4", "--hier", "--no-success-ends-episode"]
    proc, run_dir = run_script("sac_hier.py", flags + ["--stop-at", "220"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = os.path.join(run_dir, "checkpoint.pt")
    saved = torch.load(ckpt, weights_only=True)
    assert saved["global_step"] == 220 and saved["parts"]["episode"]["n"] == 20
    assert [r[0] for r in read_eval(run_dir)] == ["global_step", "150", "220"]
    lock = open(os.path.join(run_dir, "run.lock")).read()
    assert re.match(r"free: pid \d+ finished this run at global_step=220; ", lock), lock

    later, _ = run_script("sac_hier.py", ["--resume", ckpt, "--stop-at", "300"], tmp_path, run_name="unused")
    assert later.returncode == 0, later.stderr[-3000:]
    assert "the checkpoint ends 20 steps into an episode: that episode is dropped" in later.stdout
    assert [r[0] for r in read_eval(run_dir)] == ["global_step", "150", "220", "300"]
    end = torch.load(ckpt, weights_only=True)
    # the episodes ended at 50, ..., 200; the new one ran 221-270, the last 271-300 is cut by the end
    assert end["global_step"] == 300 and [saved["stats"]["ep_count"], end["stats"]["ep_count"]] == [4, 5]
    assert end["parts"]["episode"]["n"] == 30


def test_a_run_cut_after_a_periodic_checkpoint_goes_on_bit_for_bit(tmp_path):
    """--stop-at keeps the last periodic checkpoint (an episode end) rather than writing the cut state over it, so
    a later --stop-at gives the eval.csv and the weights of the run that was never cut."""
    flags = TINY + ["--env-id", "FetchReach-v4", "--hier", "--no-success-ends-episode", "--checkpoint-freq", "100"]
    (tmp_path / "whole").mkdir()
    (tmp_path / "cut").mkdir()
    whole, whole_dir = run_script("sac_hier.py", flags, tmp_path / "whole")
    assert whole.returncode == 0, whole.stderr[-3000:]
    cut, cut_dir = run_script("sac_hier.py", flags + ["--stop-at", "220"], tmp_path / "cut")
    assert cut.returncode == 0, cut.stderr[-3000:]
    ckpt = os.path.join(cut_dir, "checkpoint.pt")
    assert torch.load(ckpt, weights_only=True)["global_step"] == 200  # the episode end after 200 steps, kept
    assert "evaluate the policy of its last checkpoint with:" in cut.stdout
    later, _ = run_script("sac_hier.py", ["--resume", ckpt, "--stop-at", "300"], tmp_path / "cut", run_name="unused")
    assert later.returncode == 0, later.stderr[-3000:]
    assert "dropped" not in later.stdout
    assert read_eval(cut_dir) == read_eval(whole_dir)
    a = torch.load(os.path.join(whole_dir, "checkpoint.pt"), weights_only=True)["agent"]
    b = torch.load(ckpt, weights_only=True)["agent"]
    for net in a:
        for k, v in a[net].items():
            if torch.is_tensor(v):
                assert torch.equal(v, b[net][k]), (net, k)
