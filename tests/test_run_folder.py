"""One owner per run folder: a new run refuses a folder that holds a run; a running process holds an OS lock on its
folder (run.lock), so a second start or resume is refused at once and touches nothing; the OS frees the lock when
the process dies, SIGKILL included; benchmarks/run.py skips a run that is running elsewhere."""
import dataclasses
import fcntl
import json
import os
import signal
import sys
import time

import pytest
import torch
import tyro
from conftest import AGENTS, ROOT, TINY, load_agent, load_benchmark, read_eval, run_script, start_script

run = load_benchmark("run")


def wait_until(ready, proc, timeout=300):
    t0 = time.time()
    while not ready():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout, "timed out"
        time.sleep(0.05)


def hold_lock(run_dir):
    """Take the run folder's lock as a running script does; the caller keeps the file open to hold it."""
    os.makedirs(run_dir, exist_ok=True)
    f = open(os.path.join(run_dir, "run.lock"), "a+")
    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    f.truncate(0), f.write(str(os.getpid())), f.flush()
    return f


def snapshot(run_dir):
    return {e.name: (e.stat().st_size, e.stat().st_mtime_ns) for e in os.scandir(run_dir)}


@pytest.mark.slow
def test_second_start_is_refused_while_the_first_runs_then_the_finished_folder_is_refused(tmp_path):
    args = TINY + ["--env-id", "PandaPush-v3", "--total-timesteps", "6000", "--eval-freq", "3000"]
    first = start_script("sac_hier.py", args, tmp_path)
    lock = tmp_path / "run" / "run.lock"
    wait_until(lambda: lock.exists() and lock.read_text() == str(first.pid), first)
    wait_until(lambda: any(f.startswith("events.out") for f in os.listdir(tmp_path / "run")), first)  # all set up
    before = snapshot(tmp_path / "run")
    second, run_dir = run_script("sac_hier.py", args, tmp_path)
    assert second.returncode == 1 and f"is in use by pid {first.pid}" in second.stderr, second.stderr[-2000:]
    assert "Traceback" not in second.stderr
    assert first.poll() is None  # refused at once, while the first still runs
    after = snapshot(run_dir)
    assert set(after) == set(before)  # the second wrote no file of its own (the first logs on meanwhile)
    assert [after[k] == before[k] for k in ("args.json", "run.lock")] == [True, True]
    out, err = first.communicate(timeout=600)
    assert first.returncode == 0, err[-3000:]
    rows = read_eval(run_dir)
    assert [r[0] for r in rows] == ["global_step", "3000", "6000"]

    third, _ = run_script("sac_hier.py", args, tmp_path)  # a new run over the finished one
    assert third.returncode == 1 and "holds a run already" in third.stderr and "--run-name" in third.stderr
    assert f"--resume {os.path.join(run_dir, 'checkpoint.pt')}" in third.stderr
    assert read_eval(run_dir) == rows


SAME_SECOND = """import os, runpy, sys, time
real_time, t0 = time.time, time.time()
time.time = lambda: 1_700_000_000.0 + (real_time() - t0) / 1000  # every process started with it: the same second
sys.argv = sys.argv[1:]
sys.path[0] = os.path.dirname(sys.argv[0])  # as `python script`: its own folder first
runpy.run_path(sys.argv[0], run_name="__main__")
"""


@pytest.mark.slow
def test_default_run_names_never_collide(tmp_path):
    """`python sac_hier.py --hier & python sac_hier.py &`: the same default name; each run gets its own folder."""
    (tmp_path / "same_second.py").write_text(SAME_SECOND)
    python = (sys.executable, str(tmp_path / "same_second.py"))
    args = TINY + ["--env-id", "PandaReach-v3", "--total-timesteps", "200"]
    procs = [start_script("sac_hier.py", args + flags, tmp_path, None, python) for flags in (["--hier"], [])]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-2000:] for _, err in outs]
    name = "PandaReach-v3__sac_hier__1__1700000000"
    assert sorted(f for f in os.listdir(tmp_path) if f.startswith("PandaReach")) == [name, name + "__2"]
    for folder in (name, name + "__2"):
        assert os.path.exists(tmp_path / folder / "summary.json")
        assert json.loads((tmp_path / folder / "args.json").read_text())["run_name"] == folder
    hier = {json.loads((tmp_path / f / "args.json").read_text())["hier"] for f in (name, name + "__2")}
    assert hier == {True, False}  # one folder per run
    notes = [out for out, _ in outs if f"the run folder {str(tmp_path / name)!r} exists: this run is" in out]
    assert len(notes) == 1


def fake_checkpoint(agent, run_dir):
    """A checkpoint.pt of a TINY PandaPush run, as far as a resume reads it before it takes the run folder's lock: its
    configuration and step."""
    module = load_agent(agent)
    args = tyro.cli(module.Args, args=TINY + ["--env-id", "PandaPush-v3"])
    path = os.path.join(run_dir, "checkpoint.pt")
    torch.save({"args": {**dataclasses.asdict(args), "algo": module.ALGO}, "global_step": 100}, path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("how", ["start", "resume"])
def test_a_locked_run_folder_is_refused_and_left_untouched(agent, how, tmp_path):
    """A new start into a folder another process holds, or a --resume of the run it holds: refused, nothing touched."""
    run_dir = tmp_path / "run"
    with hold_lock(run_dir):
        (run_dir / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n")
        flags = TINY + ["--env-id", "PandaPush-v3"]
        if how == "resume":
            flags = ["--resume", fake_checkpoint(agent, run_dir)]
        before = snapshot(run_dir)
        proc, _ = run_script(agent, flags, tmp_path)
        assert proc.returncode == 1, proc.stderr[-2000:]
        assert f"error: the run folder {str(run_dir)!r} is in use by pid {os.getpid()}; left untouched" in proc.stderr
        assert snapshot(run_dir) == before


def machinery(script):
    text = open(os.path.join(ROOT, script)).read()
    return text[text.index("# TRY NOT TO MODIFY: the run machinery"):]


def test_the_run_machinery_is_the_same_in_the_three_scripts():
    """Resume, the run folder and its lock, logs, checkpoints and signals: one text, so a test of one script's
    machinery (tests/test_resume.py's signal and crash tests) holds for the three."""
    assert len(AGENTS) == 3 and len({machinery(script) for script in AGENTS}) == 1


@pytest.mark.slow
def test_sigkill_frees_the_lock_and_resume_continues(tmp_path):
    args = TINY + ["--env-id", "PandaPush-v3", "--total-timesteps", "3000", "--checkpoint-freq", "100"]
    proc = start_script("sac_hier.py", args, tmp_path)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    wait_until(ckpt.exists, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert run.lock_holder(str(tmp_path / "run")) is None  # the OS freed it
    again, run_dir = run_script("sac_hier.py", ["--resume", str(ckpt)], tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert read_eval(run_dir)[-1][0] == "3000"


def test_run_py_skips_a_run_running_elsewhere(tmp_path, capsys):
    (tmp_path / "fake.py").write_text("import sys\nopen('ran', 'w').close()\nsys.exit(0)\n")
    argv = ["--scripts", "fake.py", "--script-dir", str(tmp_path), "--env-ids", "E-v0", "--configs", "Baseline",
            "--seeds", "1", "--results", str(tmp_path / "res")]
    [one] = run.grid_from_args(run.parse_args(argv)[1])
    with hold_lock(one.run_dir):
        assert run.lock_holder(one.run_dir) == str(os.getpid())
        assert one.state() == "elsewhere"
        assert run.main(argv + ["--dry-run"]) == 0
        assert f"skip   {one.name}  (running elsewhere)" in capsys.readouterr().out
        assert run.main(argv) == 0
        out = capsys.readouterr().out
        assert "0 to run, 0 to resume, 0 finished (skipped), 1 running elsewhere (skipped)" in out
        assert "0 finished, 0 failed, 0 skipped, 1 running elsewhere" in out
        # found at launch: the plan said fresh, another process took the run since
        failed, elsewhere, interrupted = run.run_pool([one], 1)
        assert (failed, elsewhere, interrupted) == ([], [one], False)
        assert "running elsewhere: pid" in capsys.readouterr().out
    assert sorted(os.listdir(one.run_dir)) == ["run.lock"]  # no config.json, no stdout.log, nothing ran
    assert not (tmp_path / "ran").exists()
    assert run.lock_holder(one.run_dir) is None and one.state() == "fresh"


def test_run_py_clears_a_start_that_died_before_its_first_checkpoint(tmp_path):
    argv = ["--env-ids", "PandaPush-v3", "--configs", "Baseline", "--seeds", "1", "--results", str(tmp_path)]
    [one] = run.grid_from_args(run.parse_args(argv)[1])
    os.makedirs(one.run_dir)
    for f in ("args.json", "eval.csv", "events.out.tfevents.1.vm.2.0", "stdout.log", "run.lock"):
        open(os.path.join(one.run_dir, f), "w").close()
    assert one.state() == "fresh"
    one.clear_partial()
    assert sorted(os.listdir(one.run_dir)) == ["run.lock", "stdout.log"]
