"""Runs that survive: checkpoint / resume give exactly the uninterrupted run; faults and bad resumes are refused."""
import os
import signal

import pytest
import torch
from conftest import ROOT, TINY, read_eval, run_script, start_script

pytestmark = pytest.mark.slow  # real scripts on real envs, seconds to minutes each

# FetchPush-v4 (MuJoCo): its state after a reset is a function of the reset seed alone, so a resume from any
# checkpoint is exact. PyBullet keeps solver state across resets that no API restores: a run rebuilds its envs
# after each periodic checkpoint, so a crash-resume on panda-gym is exact too (tested below); a resume from the
# checkpoint of a SIGTERM, taken at any episode end, is a faithful continuation there but not bit-identical.
BASE = TINY + ["--env-id", "FetchPush-v4", "--hier", "--per", "--ise", "self-paced", "--total-timesteps", "700",
               "--eval-freq", "100", "--eval-episodes", "2", "--seed", "7"]
ARGS = BASE + ["--checkpoint-freq", "150", "--save-model"]


def final_weights(run_dir):
    model = [f for f in os.listdir(run_dir) if f.endswith(".cleanrl_model")][0]
    return torch.load(os.path.join(run_dir, model))[0]


def same_weights(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def wait_for_line(proc, prefix):
    for line in proc.stdout:
        if line.startswith(prefix):
            return line
    raise AssertionError(f"the run ended before printing {prefix!r}: {proc.stderr.read()[-2000:]}")


@pytest.fixture
def uninterrupted(agent, tmp_path_factory):
    runs = tmp_path_factory.mktemp("full")
    proc, run_dir = run_script(agent, ARGS, runs)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return read_eval(run_dir), final_weights(run_dir)


def test_sigterm_checkpoint_then_resume_is_exact(agent, uninterrupted, tmp_path):
    proc = start_script(agent, ARGS, tmp_path, "cut")
    wait_for_line(proc, "global_step=300")
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    ckpt_path = os.path.join(tmp_path, "cut", "checkpoint.pt")
    assert f"resume with:\n  python {os.path.join(ROOT, agent)} --resume {ckpt_path}\n" in out  # the short form
    ckpt = torch.load(ckpt_path, weights_only=False)
    assert 300 <= ckpt["global_step"] < 700  # stopped at the end of the episode that was running
    assert not os.path.exists(os.path.join(tmp_path, "cut", "summary.json"))

    # --resume alone (run_script adds only placement flags): the configuration comes from the checkpoint
    proc2, run_dir = run_script(agent, ["--resume", ckpt_path], tmp_path, run_name="ignored")
    assert proc2.returncode == 0, proc2.stderr[-3000:]
    assert run_dir != os.path.join(tmp_path, "cut") and not os.path.exists(run_dir)  # appends to its own folder
    assert read_eval(os.path.join(tmp_path, "cut")) == uninterrupted[0]
    assert same_weights(final_weights(os.path.join(tmp_path, "cut")), uninterrupted[1])
    assert os.path.exists(os.path.join(tmp_path, "cut", "summary.json"))


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "PandaPush-v3"])
def test_crash_resumes_from_last_good_checkpoint(agent, env_id, tmp_path):
    """SIGKILL (no handler runs) after a periodic checkpoint: eval rows written after it are dropped on resume,
    and the run ends exactly as the uninterrupted one (eval.csv and trained weights)."""
    args = [env_id if a == "FetchPush-v4" else a for a in ARGS]
    proc, full_dir = run_script(agent, args, tmp_path, run_name="full")
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = start_script(agent, args, tmp_path, "crash")
    wait_for_line(proc, "global_step=500")
    proc.kill()
    proc.communicate()
    run_dir = os.path.join(tmp_path, "crash")
    ckpt_path = os.path.join(run_dir, "checkpoint.pt")
    saved = torch.load(ckpt_path, weights_only=False)["global_step"]
    assert 150 <= saved < 500 and len(read_eval(run_dir)) - 1 > saved // 100  # rows beyond the checkpoint
    proc2, _ = run_script(agent, args + ["--resume", ckpt_path], tmp_path)
    assert proc2.returncode == 0, proc2.stderr[-3000:]
    assert read_eval(run_dir) == read_eval(full_dir)
    assert same_weights(final_weights(run_dir), final_weights(full_dir))


@pytest.fixture
def checkpoint(agent, tmp_path):
    proc, run_dir = run_script(agent, BASE + ["--checkpoint-freq", "100", "--total-timesteps", "300"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return os.path.join(run_dir, "checkpoint.pt")


@pytest.mark.parametrize("change,flag", [
    (["--env-id", "FetchSlide-v4"], "--env-id"),
    (["--buffer-size", "30000"], "--buffer-size"),
    (["--hier-buffer-size", "30000"], "--hier-buffer-size"),
    (["--no-per"], "--per"),
    (["--ise", "control"], "--ise"),
])
def test_resume_refuses_a_changed_configuration(agent, checkpoint, change, flag, tmp_path):
    args = BASE + ["--checkpoint-freq", "100", "--total-timesteps", "300"] + change + ["--resume", checkpoint]
    proc, _ = run_script(agent, args, tmp_path, timeout=120)
    assert proc.returncode != 0
    assert "refuses a changed configuration" in proc.stderr and flag in proc.stderr, proc.stderr[-2000:]


def test_resume_refuses_another_agents_checkpoint(agent, checkpoint, tmp_path):
    from conftest import AGENTS

    other = [a for a in AGENTS if a != agent]
    if not other:
        pytest.skip("one agent only")
    proc, _ = run_script(other[0], ARGS + ["--resume", checkpoint], tmp_path, timeout=120)
    assert proc.returncode != 0 and "--resume" in proc.stderr and f"not {other[0]}" in proc.stderr, proc.stderr


@pytest.mark.parametrize("content", [None, b"", b"not a checkpoint", "truncated"])
def test_missing_or_corrupt_checkpoint(agent, checkpoint, content, tmp_path):
    path = os.path.join(tmp_path, "bad.pt")
    if content == "truncated":
        data = open(checkpoint, "rb").read()
        content = data[: len(data) // 2]
    if content is not None:
        open(path, "wb").write(content)
    proc, _ = run_script(agent, ARGS + ["--resume", path], tmp_path, timeout=120)
    assert proc.returncode != 0 and "--resume" in proc.stderr
    assert ("No such file or directory" if content is None else "not a readable checkpoint") in proc.stderr, proc.stderr


def test_a_checkpoint_holding_other_objects_is_refused_unread(agent, tmp_path):
    """torch.load(weights_only=True): a pickled object that would run a command on loading is refused, not run."""
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    path = str(tmp_path / "checkpoint.pt")
    torch.save({"args": {"algo": agent[: -len("_hier.py")]}, "global_step": 1, "payload": Payload()}, path)
    proc, _ = run_script(agent, ["--resume", path], tmp_path)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"error: --resume {path!r} holds objects other than tensors and plain data (posix.system)" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not marker.exists()


def test_non_finite_loss_stops_and_keeps_the_last_checkpoint(agent, tmp_path):
    """A huge critic learning rate overflows Q within a few updates: the run stops and names step and loss."""
    args = TINY + ["--env-id", "FetchPush-v4", "--q-lr", "1e30", "--learning-starts", "210", "--checkpoint-freq",
                   "100", "--total-timesteps", "600", "--eval-freq", "600"]
    proc, run_dir = run_script(agent, args, tmp_path)
    assert proc.returncode != 0
    assert "non-finite" in proc.stderr and "global_step=" in proc.stderr, proc.stderr[-2000:]
    assert "qf" in proc.stderr or "actor_loss" in proc.stderr
    ckpt = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=False)  # still readable
    assert ckpt["global_step"] == 200
