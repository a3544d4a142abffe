"""Runs that survive: checkpoint / resume give exactly the uninterrupted run; faults and bad resumes are refused."""
import json
import os
import re
import signal
import sys
import time

import pytest
import torch
from conftest import ROOT, TINY, read_eval, run_script, start_script, tb_events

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


def on_env(args, env_id):
    return [env_id if a == "FetchPush-v4" else a for a in args]


def wait_for_line(proc, prefix):
    for line in proc.stdout:
        if line.startswith(prefix):
            return line
    raise AssertionError(f"the run ended before printing {prefix!r}: {proc.stderr.read()[-2000:]}")


def tb_rows(run_dir, tag):
    """(step, value) of a scalar as TensorBoard reads the run folder: every events file, the purges applied."""
    return tb_events(run_dir)[tag]


@pytest.mark.parametrize("env_id, signum", [("FetchPush-v4", signal.SIGTERM), ("PointMaze-S-v3", signal.SIGINT)],
                         ids=["FetchPush-v4-SIGTERM", "PointMaze-S-v3-SIGINT"])
def test_signal_checkpoint_then_resume_is_exact(agent, env_id, signum, tmp_path):
    """SIGTERM or SIGINT: the run ends its episode, checkpoints and exits 128 + the signal; `--resume` alone continues
    it to the uninterrupted run's eval.csv and weights, on MuJoCo (Fetch, PointMaze)."""
    args = on_env(ARGS, env_id)
    proc, full_dir = run_script(agent, args, tmp_path, run_name="full")
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = start_script(agent, args, tmp_path, "cut")
    wait_for_line(proc, "global_step=300")
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signum, err[-2000:]
    assert f"{signal.Signals(signum).name}: checkpointing at the end of this episode" in out
    ckpt_path = os.path.join(tmp_path, "cut", "checkpoint.pt")
    assert f"resume with:\n  python {os.path.join(ROOT, agent)} --resume {ckpt_path}\n" in out  # the short form
    ckpt = torch.load(ckpt_path, weights_only=True)
    assert 300 <= ckpt["global_step"] < 700  # stopped at the end of the episode that was running
    assert ckpt["parts"]["episode"]["n"] == 0  # at an episode end
    assert not os.path.exists(os.path.join(tmp_path, "cut", "summary.json"))

    # --resume alone (run_script adds only placement flags): the configuration comes from the checkpoint
    proc2, run_dir = run_script(agent, ["--resume", ckpt_path], tmp_path, run_name="ignored")
    assert proc2.returncode == 0, proc2.stderr[-3000:]
    assert run_dir != os.path.join(tmp_path, "cut") and not os.path.exists(run_dir)  # appends to its own folder
    assert read_eval(os.path.join(tmp_path, "cut")) == read_eval(full_dir)
    assert same_weights(final_weights(os.path.join(tmp_path, "cut")), final_weights(full_dir))
    assert os.path.exists(os.path.join(tmp_path, "cut", "summary.json"))


def test_a_second_signal_exits_at_once_and_keeps_the_last_checkpoint(tmp_path):
    """SIGINT asks for a checkpoint at the episode's end; a SIGTERM before that end exits at once (code 1, its
    message), without a checkpoint: the periodic one stays, readable. PointMaze's episodes (500 steps, random
    actions throughout, no curriculum) and full-size updates leave seconds between the two signals and the episode's
    end. The run machinery is the same in the three scripts (tests/test_run_folder.py): sac_hier.py stands for them."""
    args = TINY + ["--env-id", "PointMaze-S-v3", "--total-timesteps", "3000", "--random-steps", "3000",
                   "--batch-size", "256", "--hidden-dim", "256", "--checkpoint-freq", "100", "--eval-freq", "3000"]
    proc = start_script("sac_hier.py", args, tmp_path, "twice")
    ckpt_path = os.path.join(tmp_path, "twice", "checkpoint.pt")
    wait_for_line(proc, "global_step=600")
    saved = torch.load(ckpt_path, weights_only=True)["global_step"]
    proc.send_signal(signal.SIGINT)
    wait_for_line(proc, "SIGINT: checkpointing at the end of this episode")
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, (out[-2000:], err[-2000:])
    assert "second SIGTERM: exiting without a checkpoint; the last good one stays" in err
    assert "resume with" not in out
    ckpt = torch.load(ckpt_path, weights_only=True)
    assert ckpt["global_step"] == saved < 600  # the periodic checkpoint before the signals
    assert not os.path.exists(os.path.join(tmp_path, "twice", "summary.json"))


CRASH_IN_SECOND_SAVE = """import os, runpy, sys
import torch
real_save, saved = torch.save, []
def save(obj, f, *args, **kwargs):  # the second checkpoint: half of its file written, then the process dies
    real_save(obj, f, *args, **kwargs)
    saved.append(f)
    if len(saved) == 2:
        with open(f, "r+b") as out:
            out.truncate(os.path.getsize(f) // 2)
        os._exit(9)
torch.save = save
sys.argv = sys.argv[1:]
sys.path[0] = os.path.dirname(sys.argv[0])  # as `python script`: its own folder first
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def test_a_crash_while_writing_a_checkpoint_keeps_the_last_good_one(tmp_path):
    """The process dies halfway through writing its second checkpoint: checkpoint.pt is still the first, whole, and
    the run resumes from it to the end (sac_hier.py for the three: the machinery is the same)."""
    (tmp_path / "crash_in_save.py").write_text(CRASH_IN_SECOND_SAVE)
    python = (sys.executable, str(tmp_path / "crash_in_save.py"))
    proc = start_script("sac_hier.py", ARGS, tmp_path, "crash", python=python)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 9, err[-2000:]
    run_dir = tmp_path / "crash"
    assert (run_dir / "checkpoint.pt.tmp").stat().st_size < (run_dir / "checkpoint.pt").stat().st_size  # half
    ckpt = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert 150 <= ckpt["global_step"] < 300  # the first periodic checkpoint (every 150 steps, at an episode end)
    proc2, _ = run_script("sac_hier.py", ["--resume", str(run_dir / "checkpoint.pt")], tmp_path)
    assert proc2.returncode == 0, proc2.stderr[-3000:]
    assert read_eval(run_dir)[-1][0] == "700"


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "PandaPush-v3"])
def test_crash_resumes_from_last_good_checkpoint(agent, env_id, tmp_path):
    """SIGKILL (no handler runs) after a periodic checkpoint: eval rows written after it are dropped on resume, and
    the run ends exactly as the uninterrupted one (eval.csv and trained weights). The resume changes a logging flag
    (--log-freq 50 for 100: allowed, and it takes effect); TensorBoard reads each step once (the events the crashed
    run logged after its checkpoint are purged); summary.json times the resumed part only."""
    args = on_env(ARGS, env_id)
    proc, full_dir = run_script(agent, args, tmp_path, run_name="full")
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = start_script(agent, args, tmp_path, "crash")
    wait_for_line(proc, "global_step=500")
    proc.kill()
    proc.communicate()
    run_dir = os.path.join(tmp_path, "crash")
    ckpt_path = os.path.join(run_dir, "checkpoint.pt")
    saved = torch.load(ckpt_path, weights_only=True)["global_step"]
    assert 150 <= saved < 500 and len(read_eval(run_dir)) - 1 > saved // 100  # rows beyond the checkpoint
    t0 = time.time()
    proc2, _ = run_script(agent, args + ["--log-freq", "50", "--resume", ckpt_path], tmp_path)
    resumed_s = time.time() - t0
    assert proc2.returncode == 0, proc2.stderr[-3000:]
    assert read_eval(run_dir) == read_eval(full_dir)
    assert same_weights(final_weights(run_dir), final_weights(full_dir))
    logged = [int(s) for s in re.findall(r"^global_step=(\d+) ", proc2.stdout, re.M)]
    assert logged == list(range(50 * (saved // 50 + 1), 701, 50))  # the new --log-freq
    for tag in ("eval/success_rate", "charts/episodic_return", "charts/success_rate"):
        assert tb_rows(run_dir, tag) == tb_rows(full_dir, tag), tag  # no step twice
    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    assert 0 < summary["wall_time_s"] < resumed_s
    assert summary["sps"] == pytest.approx((700 - saved) / summary["wall_time_s"])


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
    assert proc.returncode == 1, proc.stderr[-2000:]  # the scripts' own checks exit 1 (docs/input-checks.md)
    assert "error: --resume refuses a changed configuration:\n  " + flag + ": checkpoint " in proc.stderr


def test_resume_refuses_another_agents_checkpoint(agent, checkpoint, tmp_path):
    from conftest import AGENTS

    other = [a for a in AGENTS if a != agent]
    if not other:
        pytest.skip("one agent only")
    proc, _ = run_script(other[0], ARGS + ["--resume", checkpoint], tmp_path, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"error: --resume {checkpoint!r}: written by {agent}, not {other[0]}" in proc.stderr


@pytest.mark.parametrize("content", [None, b"", b"not a checkpoint", "truncated"])
def test_missing_or_corrupt_checkpoint(agent, checkpoint, content, tmp_path):
    path = os.path.join(tmp_path, "bad.pt")
    if content == "truncated":
        data = open(checkpoint, "rb").read()
        content = data[: len(data) // 2]
    if content is not None:
        open(path, "wb").write(content)
    proc, _ = run_script(agent, ARGS + ["--resume", path], tmp_path, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"error: --resume {path!r} is not a readable checkpoint (" in proc.stderr
    assert content is not None or "No such file or directory" in proc.stderr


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
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "error: non-finite " in proc.stderr and "global_step=" in proc.stderr
    assert "qf" in proc.stderr or "actor_loss" in proc.stderr
    ckpt = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)  # still readable
    assert ckpt["global_step"] == 200
