"""docs/policy_gif.py, the README's GIF: a checkpoint of the older format (numpy arrays inside; the Table 3 grid's
code, 59e5a4a) is read without running anything in it and converted into today's format, losing nothing: today's
script resumes the converted checkpoint to the same eval.csv as the old code's uninterrupted run."""
import importlib.util
import os
import subprocess

import pytest
import torch
from conftest import ROOT, TINY, read_eval, run_script

pytestmark = pytest.mark.slow  # real scripts on real envs

OLD = "59e5a4a"  # the last commit of the older checkpoint format, the code the Table 3 grid runs
ARGS = TINY + ["--env-id", "FetchPush-v4", "--hier", "--per", "--ise", "self-paced", "--total-timesteps", "400",
               "--eval-freq", "100", "--eval-episodes", "2", "--checkpoint-freq", "150"]  # MuJoCo: exact resumes


def load_policy_gif():
    spec = importlib.util.spec_from_file_location("policy_gif", os.path.join(ROOT, "docs", "policy_gif.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def old_code(tmp_path):
    """The agent scripts and modules of the older format, from the repository's history."""
    code = tmp_path / "old"
    code.mkdir()
    for name in ("sac_hier.py", "td3_hier.py", "ddpg_hier.py", "buffers.py", "curriculum.py"):
        show = subprocess.run(["git", "show", f"{OLD}:{name}"], cwd=ROOT, capture_output=True, text=True)
        if show.returncode != 0:
            pytest.skip(f"commit {OLD} is not in this clone's history ({show.stderr.strip()})")
        (code / name).write_text(show.stdout)
    return code


def test_an_old_checkpoint_converts_and_resumes_to_the_same_run(agent, old_code, tmp_path):
    proc, run_dir = run_script(str(old_code / agent), ARGS, tmp_path)  # the old code, uninterrupted
    assert proc.returncode == 0, proc.stderr[-3000:]
    old_ckpt = os.path.join(run_dir, "checkpoint.pt")
    with pytest.raises(Exception, match="numpy"):  # today's plain weights_only load refuses it
        torch.load(old_ckpt, weights_only=True)
    policy_gif = load_policy_gif()
    saved = policy_gif.load(old_ckpt)
    step = saved["global_step"]
    assert step < 400  # the run went on after its last checkpoint: the resume below has steps to redo
    new_dir = tmp_path / "converted"
    new_dir.mkdir()
    new_ckpt = str(new_dir / "checkpoint.pt")
    assert policy_gif.convert(saved, new_ckpt) == agent[: -len("_hier.py")]
    new = torch.load(new_ckpt, weights_only=True)  # today's format: tensors and plain data only
    assert new["global_step"] == step and "actor" in new["agent"] and new["parts"]["b_hier"]["offered"] == 0

    proc, _ = run_script(agent, ["--resume", new_ckpt], tmp_path)  # today's script continues it
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"resumed {new_dir} at global_step={step}" in proc.stdout
    assert read_eval(new_dir) == read_eval(run_dir)  # every evaluation after the checkpoint is the old run's
