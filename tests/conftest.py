"""Shared helpers: run a training script as a subprocess, the way a user does."""
import csv
import importlib.util
import os
import subprocess
import sys

import pytest
import torch

if os.environ.get("PYTEST_XDIST_WORKER"):  # pytest -n: the workers share the cores, one torch thread each
    torch.set_num_threads(1)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
AGENTS = [s for s in ("sac_hier.py", "td3_hier.py", "ddpg_hier.py") if os.path.exists(os.path.join(ROOT, s))]

def load_benchmark(name):
    """Import benchmarks/{name}.py (not a package) once, as module hier_{name}."""
    key = f"hier_{name}"
    if key not in sys.modules:
        spec = importlib.util.spec_from_file_location(key, os.path.join(ROOT, "benchmarks", f"{name}.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]


def load_agent(script):
    """Import an agent script (its training loop is under __main__) as the module of its own name, once."""
    name = script[:-3]
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, script))
        sys.modules[name] = importlib.util.module_from_spec(spec)  # tyro reads the module's source
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


# a tiny, fast budget: small networks and batches, few steps, short evaluations
TINY = ["--total-timesteps", "300", "--learning-starts", "100", "--random-steps", "100", "--eval-freq", "150",
        "--eval-episodes", "1", "--batch-size", "32", "--hidden-dim", "32", "--update-every", "25",
        "--buffer-size", "20000", "--hier-buffer-size", "20000", "--log-freq", "100"]


def run_script(script, args, runs_dir, timeout=600, run_name="run"):
    """Run `python script args --runs-dir runs_dir --run-name run_name`; returns (CompletedProcess, run dir)."""
    cmd = [sys.executable, os.path.join(ROOT, script), *args, "--runs-dir", str(runs_dir), "--run-name", run_name,
           "--threads", "1"]  # one torch thread: on a loaded 2-core machine two threads contend badly
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(runs_dir), env=env)
    return proc, os.path.join(str(runs_dir), run_name)


def start_script(script, args, runs_dir, run_name="run", python=(sys.executable,)):
    """Start `python script args --runs-dir runs_dir --run-name run_name` in the background; returns the Popen.
    run_name None: the script's default name; python: the command that runs the script."""
    cmd = [*python, os.path.join(ROOT, script), *args, "--runs-dir", str(runs_dir), "--threads", "1"]
    if run_name is not None:
        cmd += ["--run-name", run_name]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(runs_dir), env=env)


# the Ctrl-C tests' stand-in for an agent script: it marks its run folder "started", prints a progress line and
# sleeps; on SIGTERM it writes checkpoint.pt ("saved") and exits 143, as a script does
SLOW_SCRIPT = """import os, signal, sys, time
argv = sys.argv[1:]
run_dir = os.path.join(argv[argv.index("--runs-dir") + 1], argv[argv.index("--run-name") + 1])
def on_term(signum, frame):
    open(os.path.join(run_dir, "checkpoint.pt"), "w").write("saved")
    sys.exit(143)
signal.signal(signal.SIGTERM, on_term)
open(os.path.join(run_dir, "started"), "w").close()
print("global_step=40", flush=True)
time.sleep(120)
"""


def tb_events(run_dir):
    """{tag: [(step, value), ...]} of a run folder's TensorBoard scalars, read as TensorBoard reads them
    (benchmarks/scalars.py, the project's one reader of events)."""
    return load_benchmark("scalars").scalar_events(str(run_dir))


def read_eval(run_dir):
    with open(os.path.join(run_dir, "eval.csv")) as f:
        return list(csv.reader(f))


@pytest.fixture(params=AGENTS)
def agent(request):
    return request.param
