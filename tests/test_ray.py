"""benchmarks/run.py --ray on a real Ray head started here: the grid gives the local runner's results, a run whose
Ray worker is SIGKILLed is retried and resumes from its checkpoint, Ctrl-C checkpoints the runs and exits 130, a
results folder that a node does not see is refused before anything runs."""
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest
from conftest import ROOT, SLOW_SCRIPT, load_benchmark, read_eval

run = load_benchmark("run")
ray = pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray")  # one pytest worker runs this file: one Ray head, not one per worker

RUN_PY = os.path.join(ROOT, "benchmarks", "run.py")
# a tiny, fast budget (as conftest's TINY, split into run.py's own flags and --extra)
TINY_GRID = ["--env-ids", "PandaReach-v3", "--seeds", "1", "--total-timesteps", "300", "--eval-freq", "150",
             "--eval-episodes", "1", "--checkpoint-freq", "100", "--extra",
             "--learning-starts 100 --random-steps 100 --batch-size 32 --hidden-dim 32 --update-every 25 "
             "--buffer-size 20000 --hier-buffer-size 20000 --log-freq 50"]
COMPLETE = {"args.json", "config.json", "eval.csv", "summary.json", "stdout.log", "checkpoint.pt", "run.lock"}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Head:
    """`ray start --head --block` as its own process group, with its own temp dir and auth token; `wrap` runs it
    inside another command (e.g. a mount namespace). stop() ends that process group, and only it."""

    def __init__(self, wrap=()):
        self.temp = tempfile.mkdtemp(prefix="ray")  # short: Ray limits the length of its socket paths
        token = os.path.join(self.temp, "token")
        with open(token, "w") as f:
            f.write(secrets.token_hex(32))
        # the agents start slowly on a loaded machine: give them minutes where Ray reads this (2.61 does not)
        self.env = dict(os.environ, RAY_AUTH_TOKEN_PATH=token, RAY_USAGE_STATS_ENABLED="0", OMP_NUM_THREADS="1",
                        RAY_agent_register_timeout_ms="600000")
        self.port = free_port()
        cmd = [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block", "--num-cpus", "2",
               "--port", str(self.port), "--temp-dir", self.temp, "--include-dashboard", "false"]
        for flag in ("--ray-client-server-port", "--dashboard-agent-grpc-port", "--dashboard-agent-listen-port",
                     "--runtime-env-agent-port", "--metrics-export-port"):
            cmd += [flag, str(free_port())]  # not the defaults: heads of other tests, or other users, may hold them
        self.log = open(os.path.join(self.temp, "head.log"), "w")
        self.proc = subprocess.Popen([*wrap, *cmd], stdout=self.log, stderr=subprocess.STDOUT, env=self.env,
                                     start_new_session=True)
        deadline = time.time() + 150
        while "Ray runtime started" not in open(self.log.name).read():
            if self.proc.poll() is not None or time.time() > deadline:
                with open(self.log.name) as f:
                    why = f.read()[-3000:]
                self.stop()  # removes the log with the temp dir
                raise AssertionError(f"the Ray head did not start: {why}")
            time.sleep(0.2)
        self.address = f"127.0.0.1:{self.port}"

    def runner(self, *argv, **kw):
        """Start run.py on this head (under nice, as everything here)."""
        cmd = ["nice", "-n", "10", sys.executable, RUN_PY, *argv, "--ray", self.address]
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env, **kw)

    def stop(self):
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=30)
        except ProcessLookupError:
            pass
        self.log.close()
        if self.proc.returncode != 0:
            with open(self.log.name) as f:  # kept in pytest's output when a test fails
                print(f.read()[-3000:])
        shutil.rmtree(self.temp, ignore_errors=True)


def start_head(wrap=(), tries=3):
    """A Head; tried again when it does not come up (on a loaded machine Ray's agents may start too slowly)."""
    for i in range(tries):
        try:
            return Head(wrap)
        except AssertionError:
            if i == tries - 1:
                raise


@pytest.fixture(scope="module")
def head():
    h = start_head()
    yield h
    h.stop()


def local_grid(results, *argv):
    cmd = ["nice", "-n", "10", sys.executable, RUN_PY, *argv, "--results", str(results), "--workers", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def pids_of(run_name, results):
    """The pids of the scripts running `run_name` into `results` (their command line says so)."""
    pids = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = f.read().decode(errors="replace").split("\0")
        except OSError:
            continue
        if run_name in argv and str(results) in argv and "--run-name" in argv:
            pids.append(int(pid))
    return pids


def parent_of(pid):
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[1])


@pytest.mark.slow
def test_grid_on_ray_gives_the_local_runners_results(head, tmp_path):
    grid = TINY_GRID + ["--configs", "Baseline [HER]", "HiER+ [HER]"]
    local_grid(tmp_path / "local", *grid)
    t0 = time.time()
    proc = head.runner(*grid, "--results", str(tmp_path / "ray"))
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, out + err
    print(f"Ray grid of 2 runs: {time.time() - t0:.0f} s")
    assert "2 runs in" in out and "Ray at 127.0.0.1" in out and "2 CPU(s)" in out
    assert "2 finished, 0 failed" in out and out.count("] done   sac_hier__PandaReach-v3__") == 2
    assert "progress: 2 finished, 0 running, 0 left, 0 failed; 600 of 600 env steps (100 %)" in out
    names = sorted(os.listdir(tmp_path / "local"))
    assert names == ["sac_hier__PandaReach-v3__baseline_her__s1", "sac_hier__PandaReach-v3__hierplus_her__s1"]
    assert sorted(n for n in os.listdir(tmp_path / "ray") if not n.startswith(".")) == names
    assert not [n for n in os.listdir(tmp_path / "ray") if n.startswith(".ray-probe")]  # the driver cleans up
    for name in names:
        files = set(os.listdir(tmp_path / "ray" / name))
        assert COMPLETE <= files, files
        assert read_eval(tmp_path / "ray" / name) == read_eval(tmp_path / "local" / name)
        assert [r[0] for r in read_eval(tmp_path / "ray" / name)] == ["global_step", "150", "300"]


@pytest.mark.slow
def test_a_killed_ray_worker_is_retried_and_the_run_resumes_from_its_checkpoint(head, tmp_path):
    grid = TINY_GRID + ["--configs", "HiER+ [HER]", "--total-timesteps", "2000", "--eval-freq", "500",
                        "--checkpoint-freq", "250"]
    local_grid(tmp_path / "local", *grid)
    name = "sac_hier__PandaReach-v3__hierplus_her__s1"
    results = tmp_path / "ray"
    t0 = time.time()
    proc = head.runner(*grid, "--results", str(results), "--ray-retries", "2")
    ckpt = results / name / "checkpoint.pt"
    while not (ckpt.exists() and (pids := pids_of(name, results))):
        assert proc.poll() is None and time.time() - t0 < 300, proc.communicate()
        time.sleep(0.1)
    [script] = pids
    worker = parent_of(script)  # the Ray worker that runs the task
    assert "ray" in open(f"/proc/{worker}/cmdline").read().lower()
    os.kill(worker, signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, out + err
    print(f"killed Ray worker {worker} (script {script}); the grid ended {time.time() - t0:.0f} s after its start")
    assert "1 finished, 0 failed" in out
    log = (results / name / "stdout.log").read_text()
    assert log.count(f"resumed from {ckpt}") == 1  # one retry, from the checkpoint
    assert read_eval(results / name) == read_eval(tmp_path / "local" / name)


@pytest.mark.slow
def test_ctrl_c_cancels_the_ray_tasks_whose_scripts_checkpoint(head, tmp_path):
    (tmp_path / "slow.py").write_text(SLOW_SCRIPT)
    results = tmp_path / "res"
    argv = ["--scripts", "slow.py", "--script-dir", str(tmp_path), "--env-ids", "E-v0", "--configs", "Baseline",
            "HiER", "ISE", "--seeds", "1", "--total-timesteps", "100", "--results", str(results),
            "--term-timeout", "20", "--progress-every", "0.5"]
    proc = head.runner(*argv)
    started = [results / f"slow__E-v0__{c}__s1" / "started" for c in ("baseline", "hier")]
    deadline = time.time() + 120
    while not all(p.exists() for p in started) and time.time() < deadline:
        time.sleep(0.1)
    assert all(p.exists() for p in started), proc.communicate()
    time.sleep(1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, out + err
    assert "sending SIGTERM to 2 running run(s)" in err
    assert "progress: 0 finished, 2 running, 1 left, 0 failed; 80 of 300 env steps" in out
    for p in started:
        assert (p.parent / "checkpoint.pt").read_text() == "saved"
    assert not (results / "slow__E-v0__ise__s1").exists()  # the queued run never started
    dry = subprocess.run([sys.executable, RUN_PY, *argv, "--dry-run"], capture_output=True, text=True, timeout=60)
    assert "3 runs: 1 to run, 2 to resume, 0 finished" in dry.stdout


FAILS = """import os, sys
open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "tries"), "a").write("1\\n")  # one line per start
print("something broke", flush=True)
sys.exit(3)
"""


@pytest.mark.slow
def test_a_run_that_exits_non_zero_is_not_retried(head, tmp_path):
    """Ray retries a run whose worker or node died, not one whose script failed (docs/cluster.md): it runs once and
    is listed as failed with its exit code and log tail, as locally."""
    (tmp_path / "fails.py").write_text(FAILS)
    argv = ["--scripts", "fails.py", "--script-dir", str(tmp_path), "--env-ids", "E-v0", "--configs", "Baseline",
            "--seeds", "1", "--total-timesteps", "100", "--results", str(tmp_path / "res"), "--ray-retries", "2"]
    proc = head.runner(*argv)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, out + err
    assert (tmp_path / "tries").read_text() == "1\n"
    assert "0 finished, 1 failed" in out
    assert "FAILED fails__E-v0__baseline__s1: exit code 3; last lines of" in out and "something broke" in out


def test_probe_is_looked_for_on_the_node(tmp_path):
    probe = (str(tmp_path / ".ray-probe-x"), "abc")
    assert not run.probe_visible(probe)  # not written
    (tmp_path / ".ray-probe-x").write_text("abd")
    assert not run.probe_visible(probe)  # another driver's
    (tmp_path / ".ray-probe-x").write_text("abc")
    assert run.probe_visible(probe)
    assert not run.probe_visible((str(tmp_path / "elsewhere" / ".ray-probe-x"), "abc"))


def can_unshare():
    return shutil.which("unshare") and subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(not can_unshare(), reason="needs a mount namespace to hide a folder: unshare -m, as root "
                    "(sudo python -m pytest tests/test_ray.py -k does_not_see; docs/testing.md)")
def test_a_results_folder_a_node_does_not_see_is_refused(tmp_path):
    """The head (the only node) runs in a mount namespace where an empty tmpfs hides the results folder: its
    check really looks for the driver's probe file, does not find it, and nothing runs."""
    results = tmp_path / "res"
    results.mkdir()
    hide = f"mount -t tmpfs none {results} && exec \"$@\""
    h = start_head(["unshare", "-m", "--propagation", "private", "sh", "-c", hide, "sh"])
    try:
        proc = h.runner(*TINY_GRID, "--configs", "Baseline [HER]", "--results", str(results))
        out, err = proc.communicate(timeout=300)
    finally:
        h.stop()
    assert proc.returncode == 1, out + err
    assert err.strip().splitlines()[-1] == f"error: --results {results} is not visible on node {socket.gethostname()}"
    assert "Traceback" not in err
    assert [n for n in os.listdir(results)] == []  # nothing ran; the probe file is gone
