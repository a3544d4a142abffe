"""Run the paper's experiment grids: (script x env x config x seed), resumable, N runs at a time.

    python benchmarks/run.py --preset table3 --workers 2 --results runs/paper
    python benchmarks/run.py --scripts sac_hier.py --env-ids PandaSlide-v3 \\
        --configs "Baseline [HER]" "HiER+ [HER]" --seeds 1 2 3 --results runs/slide
    python benchmarks/run.py --preset table4 --results /shared/hier --print-commands > cmds.txt   # SLURM / parallel
    python benchmarks/run.py --preset table3 --results /shared/hier --ray auto      # on a Ray cluster
    python benchmarks/run.py --list-presets

The same command skips finished runs and resumes checkpointed ones; Ctrl-C: the runs checkpoint, exit code 130.
Labels, run folders and the rules: docs/reproducing.md; --ray: docs/cluster.md.
"""

import argparse
import collections
import concurrent.futures
import contextlib
import csv
import ctypes
import datetime
import fcntl
import glob
import itertools
import json
import logging
import os
import platform
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scalars  # noqa: E402
from labels import ISE_MODES, Config, parse_config, reserved  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PANDA = ["PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"]
FETCH = ["FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4"]
ENV_FLAGS = {"FetchSlide-v4": ["--her-strategy", "final_valid"]}  # the authors' FetchSlide runs (HER before a fall)
MAZES = ["PointMaze-Wall-v3", "PointMaze-S-v3"]
SLIDE = ["PandaSlide-v3"]
PAPER_BUDGET = {"total_timesteps": 500_000, "eval_freq": 10_000, "eval_episodes": 100, "seeds": list(range(1, 11))}
PACKAGES = ("torch", "numpy", "gymnasium", "gymnasium-robotics", "mujoco", "pybullet", "panda-gym")  # in config.json
EXPORTED = ("eval.csv", "args.json", "config.json", "summary.json", "patch.diff", "scalars.csv")  # no checkpoint,
# log, events or lock: scalars.csv is what --export reads from the events, patch.diff a modified checkout's diff

# ----------------------------------------------------------------------------- presets

ALL16 = [f"{a}{c}" for a in ("Baseline", "HiER", "ISE", "HiER+") for c in ("", " [HER]", " [PER]", " [HER & PER]")]
FOUR = ["Baseline", "Baseline [HER]", "HiER", "HiER [HER]"]


def _preset(what, env_ids, configs, scripts=("sac_hier.py",)):
    return {"description": what, "scripts": list(scripts), "env_ids": env_ids, "configs": configs, **PAPER_BUDGET}


PRESETS = {
    "table3": _preset("Tab. 3: Panda-Gym, the 3 simplified configs", PANDA,
                      ["Baseline [HER]", "HiER [HER]", "HiER+ [HER]"]),
    "table4": _preset("Tab. 4/5: Panda-Gym, all 16 configs (HER, PER, ISE, HiER)", PANDA, ALL16),
    "table6": _preset("Tab. 6: Fetch (paper: v2, here v4)", FETCH, FOUR),
    "table7": _preset("Tab. 7: PointMaze mazes (gamma 1 is the scripts' maze default)", MAZES, FOUR),
    "table8": _preset("Tab. 8 / Fig. 16: E2H-ISE c modes with/without HER and HiER, no PER, PandaSlide", SLIDE,
                      [f"{a}{c} [ise={m}]" for a in ("ISE", "HiER+") for c in ("", " [HER]") for m in ISE_MODES]),
    "table9": _preset("Tab. 9 / Fig. 17: TD3 and DDPG without HER (the authors' runs), Baseline vs HiER+, Panda-Gym",
                      PANDA, ["Baseline", "HiER+"], ["td3_hier.py", "ddpg_hier.py"]),
    "fig13-14": _preset("Figs. 13a-b/14: lambda modes, no HER/PER/ISE, PandaSlide (ama: M = 0 as in the caption)",
                        SLIDE, ["Baseline", "HiER [lambda=fix]", "HiER [lambda=predefined]",
                                "HiER [lambda=ama, hier-ama-m=0]"]),
    "fig15": _preset("Figs. 13c/15: xi modes, HER + ISE, no PER, PandaSlide (ISE [HER]: without HiER)", SLIDE,
                     ["ISE [HER]", "HiER+ [HER] [xi=fix 0.25]", "HiER+ [HER] [xi=fix 0.5]",
                      "HiER+ [HER] [xi=prioritized]"]),
    "smoke": _preset("tiny check of the harness: 1 env, 2 configs, 1 seed, 2000 steps", ["PandaPush-v3"],
                     ["Baseline [HER]", "HiER+ [HER]"]),
}
PRESETS["smoke"].update(total_timesteps=2000, eval_freq=1000, eval_episodes=5, seeds=[1])

# ----------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Run:
    script: str  # absolute path
    env_id: str
    config: Config
    seed: int
    name: str
    run_dir: str  # absolute path
    command: tuple  # full argv of a fresh launch (without --resume)

    @property
    def checkpoint(self):
        return os.path.join(self.run_dir, "checkpoint.pt")

    def finished(self):
        """summary.json at this command's last step: a run cut by an earlier --stop-at goes on with a later one."""
        summary = os.path.join(self.run_dir, "summary.json")
        return os.path.exists(summary) and read_json(summary).get("global_step", total_steps(self)) >= total_steps(self)

    def state(self):
        """'done' (finished), 'elsewhere' (another process holds its lock), 'resume' (checkpoint.pt) or 'fresh'."""
        if self.finished():
            return "done"
        if lock_holder(self.run_dir):
            return "elsewhere"
        return "resume" if os.path.exists(self.checkpoint) else "fresh"

    def clear_partial(self):
        """Remove what a start that died before its first checkpoint wrote (run.lock stays: a lock is never deleted)."""
        for path in ["args.json", "eval.csv", "events.out.tfevents.*"]:
            for f in glob.glob(os.path.join(glob.escape(self.run_dir), path)):
                os.remove(f)

    def prepare(self, state):
        """Before a launch: a fresh run's folder cleared (clear_partial), config.json written."""
        if state == "fresh":
            self.clear_partial()
        write_config(self)

    def argv(self, state):
        return list(self.command) + (["--resume", self.checkpoint] if state == "resume" else [])


def lock_holder(run_dir):
    """The pid (text) of the process that holds the run folder's lock (the scripts' run.lock), or None."""
    with contextlib.suppress(FileNotFoundError), open(os.path.join(run_dir, "run.lock")) as f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)  # released when f closes
        except BlockingIOError:
            return f.read().strip() or "?"
    return None


def expand(grid, results, python=sys.executable, script_dir=ROOT, checkpoint_freq=None, extra=()):
    """The grid (a preset's keys) as Runs, seed-major; labels are parsed and de-duplicated by their canonical form."""
    for token in extra:
        name = token.split("=", 1)[0]
        if name.startswith("--") and reserved(name[2:]):
            raise ValueError(f"--extra may not set {name}: the label, the runner or its own flag sets it")
    parsed = {}
    for label in grid["configs"]:
        cfg = parse_config(label)
        if parsed.setdefault(cfg.slug, cfg) != cfg:
            raise ValueError(f"configs {parsed[cfg.slug].label!r} and {cfg.label!r} have the same slug")
    results, runs = os.path.abspath(results), []
    budget = [x for k in list(PAPER_BUDGET)[:3] for x in ("--" + k.replace("_", "-"), str(grid[k]))]  # steps, evals
    checkpoint = ["--checkpoint-freq", str(checkpoint_freq)] if checkpoint_freq is not None else []
    axes = [dict.fromkeys(grid[k]) for k in ("seeds", "scripts", "env_ids")] + [parsed.values()]
    for seed, script, env_id, cfg in itertools.product(*axes):
        script = os.path.abspath(os.path.join(script_dir, script))
        stem = os.path.splitext(os.path.basename(script))[0]
        name = f"{stem}__{re.sub(r'[^A-Za-z0-9._-]', '-', env_id)}__{cfg.slug}__s{seed}"
        cmd = [python, script, "--env-id", env_id, "--seed", str(seed), *budget, *cfg.flags, *ENV_FLAGS.get(env_id, [])]
        cmd += [*checkpoint, "--runs-dir", results, "--run-name", name, "--threads", "1", *extra]
        runs.append(Run(script, env_id, cfg, seed, name, os.path.join(results, name), tuple(cmd)))
    return runs


def script_commit(script):
    """(the git commit of the script's checkout, + " (modified)" if it or its modules differ; the diff of those, or
    ""); (None, "") outside git."""
    where = {"cwd": os.path.dirname(script), "capture_output": True, "text": True}
    head = subprocess.run(["git", "rev-parse", "HEAD"], **where)
    if head.returncode != 0:
        return None, ""
    code = [os.path.basename(script), "buffers.py", "curriculum.py"]
    diff = subprocess.run(["git", "diff", "HEAD", "--", *code], **where).stdout
    return head.stdout.strip() + (" (modified)" if diff else ""), diff


def read_json(path):
    """The JSON object in the file, or {} when it is missing or unreadable."""
    with contextlib.suppress(OSError, ValueError), open(path) as f:
        return json.load(f)
    return {}


def run_flags(command):
    """A run's command without the interpreter, the script and the --runs-dir value: a folder copied back moved."""
    flags = list(command[2:])
    if "--runs-dir" in flags:
        del flags[flags.index("--runs-dir") + 1]
    return flags


def cpu_info(path="/proc/cpuinfo"):
    """The fields of the first processor in /proc/cpuinfo (``model name``, ``cpu MHz``, ``flags``, ...); {} where
    there is no such file (not Linux). The one reader of it: throughput.py's machine() takes it from here."""
    with contextlib.suppress(OSError), open(path) as f:
        return dict(re.findall(r"^(.+?)\s*: (.*)$", f.read().split("\n\n")[0], re.M))
    return {}


def machine(python):
    """This machine's CPU model and usable cores, and the versions of PACKAGES in the run's interpreter ``python``:
    a seed repeats its run bit for bit only where these are the same."""
    cpu = cpu_info().get("model name") or platform.processor() or platform.machine()
    code = "import importlib.metadata as m, json; print(json.dumps([(d.name, d.version) for d in m.distributions()]))"
    found = {}  # a package that the interpreter lacks (or an interpreter that fails) is null
    with contextlib.suppress(OSError, ValueError, TypeError, subprocess.TimeoutExpired):
        out = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=60)
        found = {re.sub(r"[-_.]+", "-", str(name)).lower(): version for name, version in json.loads(out.stdout)}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cores": cores, "packages": {p: found.get(p) for p in PACKAGES}}


def write_config(run, here=True):
    """config.json: what the report needs to name the run, and the commit of each code and (``here``: the run is
    launched on this machine) the machine that ran a part of it, a new entry when it differs from the last."""
    os.makedirs(run.run_dir, exist_ok=True)
    path = os.path.join(run.run_dir, "config.json")
    old = read_json(path)
    commits, machines = old.get("commits", []), old.get("machines", [])
    commit, diff = script_commit(run.script)
    if commits[-1:] != [commit]:
        commits.append(commit)
    now = machine(run.command[0]) if here else None
    if now is not None and machines[-1:] != [now]:
        machines.append(now)
    config = {"config": run.config.label, "script": os.path.basename(run.script), "env_id": run.env_id}
    config.update(seed=run.seed, commits=commits, machines=machines, command=list(run.command))
    if diff:  # a modified checkout: its diff against the commit, beside config.json
        with open(os.path.join(run.run_dir, "patch.diff"), "w") as f:
            f.write(diff)
        config["patch"] = "patch.diff"
    with open(path + ".tmp", "w") as f:
        json.dump(config, f, indent=2)
    os.replace(path + ".tmp", path)


def log_tail(path, lines=20):
    with contextlib.suppress(OSError), open(path, errors="replace") as f:
        return "".join(f.readlines()[-lines:])
    return "(no stdout.log)\n"


def _interrupt(signum, frame):
    raise KeyboardInterrupt


# ----------------------------------------------------------------------------- dispatch: threads or Ray tasks


def execute(run, term_timeout, stopping=None, killing=None, probe=None, lock_wait=0.0, preexec_fn=None):
    """One run, in a thread of the local pool or a Ray task; its state is read from its folder now (a retried Ray
    task resumes). Returns ("exit", rc), ("elsewhere", pid), ("error", why) or ("unseen", node). On `stopping` or
    ray.cancel the script gets SIGTERM, then SIGKILL after term_timeout s or on `killing`."""
    if probe is not None and not probe_visible(probe):
        return ("unseen", socket.gethostname())
    deadline = time.time() + lock_wait
    while (state := run.state()) == "elsewhere" and time.time() < deadline:
        time.sleep(0.5)  # a retry: the script of the try that died may still be going down
    if state == "done":
        return ("exit", 0)
    if state == "elsewhere":
        return ("elsewhere", lock_holder(run.run_dir) or "?")
    run.prepare(state)
    with open(os.path.join(run.run_dir, "stdout.log"), "a" if state == "resume" else "w") as log:
        if state == "resume":
            log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} resumed from {run.checkpoint} ===\n")
            log.flush()
        io = {"stdout": log, "stderr": subprocess.STDOUT, "stdin": subprocess.DEVNULL, "preexec_fn": preexec_fn}
        try:  # own session: a terminal Ctrl-C reaches the runner only, which then stops the runs
            env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
            proc = subprocess.Popen(run.argv(state), env=env, start_new_session=True, **io)
        except OSError as e:
            log.write(f"cannot start: {e}\n")
            return ("error", f"cannot start: {e}")
        with contextlib.suppress(KeyboardInterrupt):  # ray.cancel
            while proc.poll() is None and not (stopping and stopping.is_set()):
                time.sleep(0.2)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # the scripts checkpoint and exit
        deadline = time.time() + term_timeout
        while proc.poll() is None and time.time() < deadline and not (killing and killing.is_set()):
            with contextlib.suppress(KeyboardInterrupt):  # ray.cancel again: the script still gets its term_timeout s
                time.sleep(0.05)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return ("exit", proc.returncode)


class LocalBackend:
    """Each run in a thread of this runner, whose script is a subprocess, `workers` at a time."""

    def __init__(self, workers, term_timeout=120.0):
        self.workers = workers
        self.term_timeout = term_timeout
        self.stopping = threading.Event()  # set: the scripts get SIGTERM
        self.killing = threading.Event()  # set: and SIGKILL
        self.pool = concurrent.futures.ThreadPoolExecutor(workers)

    def capacity(self):
        return self.workers

    def submit(self, run):
        return self.pool.submit(execute, run, self.term_timeout, self.stopping, self.killing)

    def stop(self):
        """The running scripts get SIGTERM and term_timeout s to checkpoint, then SIGKILL."""
        self.stopping.set()
        try:
            self.pool.shutdown()
        except KeyboardInterrupt:  # a second Ctrl-C: do not wait
            self.killing.set()
            self.pool.shutdown()

    def close(self):
        self.pool.shutdown()


def die_with_parent():
    """In a child: get SIGKILL when the parent dies (Linux), so a dead Ray worker takes its run's script along."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG


def probe_visible(probe):
    """On a node: does it see the probe file (path, token) that the driver wrote into the results folder?"""
    path, token = probe
    with contextlib.suppress(OSError), open(path) as f:
        return f.read() == token
    return False


def probe_task(probe):
    return probe_visible(probe), socket.gethostname()


class Unseen(Exception):
    """A node that got work does not see the results folder."""


class RayBackend:
    """Each run a Ray task needing one CPU; a task whose worker or node dies is retried `retries` times."""

    def __init__(self, address, results, retries, term_timeout, workers=None):
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        self.ray = ray
        self.affinity = NodeAffinitySchedulingStrategy
        self.term_timeout = term_timeout
        for module in {sys.modules[__name__], sys.modules[Config.__module__]}:
            if module.__name__ != "__main__":  # Ray ships __main__'s functions by value, modules by name
                ray.cloudpickle.register_pickle_by_value(module)
        local = {"num_cpus": workers} if address == "local" else {}
        ray.init(address=address, logging_level=logging.WARNING, **local)
        results = os.path.abspath(results)
        os.makedirs(results, exist_ok=True)
        token = uuid.uuid4().hex
        self.probe = (os.path.join(results, f".ray-probe-{token}"), token)
        with open(self.probe[0], "w") as f:
            f.write(token)
        self.task = ray.remote(execute).options(num_cpus=1, max_retries=retries, retry_exceptions=False)
        self.refs = {}  # future: its ObjectRef
        self.cpus, self.cpus_at = 1, 0.0

    def check_nodes(self):
        """Every alive node with CPUs looks for the probe file; raises Unseen(node) for one that does not see it."""
        nodes = [n for n in self.ray.nodes() if n["Alive"] and n["Resources"].get("CPU", 0) > 0]
        probe = self.ray.remote(probe_task)
        refs = [probe.options(num_cpus=0, scheduling_strategy=self.affinity(n["NodeID"], soft=False)).remote(self.probe)
                for n in nodes]
        for seen, node in self.ray.get(refs):
            if not seen:
                raise Unseen(node)

    def capacity(self):
        if time.time() - self.cpus_at > 10:  # nodes may join or leave while the grid runs
            self.cpus, self.cpus_at = max(1, int(self.ray.cluster_resources().get("CPU", 0))), time.time()
        return self.cpus

    def submit(self, run):
        ref = self.task.remote(run, self.term_timeout, probe=self.probe, lock_wait=30.0, preexec_fn=die_with_parent)
        future = ref.future()
        self.refs[future] = ref
        return future

    def stop(self):
        """Cancel the tasks: each SIGTERMs its script and waits for its checkpoint; force what is left after that."""
        refs = [ref for future, ref in self.refs.items() if not future.done()]
        for ref in refs:
            self.ray.cancel(ref)
        with contextlib.suppress(KeyboardInterrupt):
            refs = self.ray.wait(refs, num_returns=len(refs), timeout=self.term_timeout + 10)[1]
        for ref in refs:
            self.ray.cancel(ref, force=True)

    def close(self):
        with contextlib.suppress(OSError):
            os.remove(self.probe[0])
        self.ray.shutdown()


# ----------------------------------------------------------------------------- progress


def total_steps(run):  # a --stop-at in --extra ends the run there, before its schedules' --total-timesteps
    return int(run.command[run.command.index("--stop-at" if "--stop-at" in run.command else "--total-timesteps") + 1])


def steps_done(run):
    """Env steps a run has done: all when it finished, else the last global_step= its stdout.log printed."""
    if run.finished():
        return total_steps(run)
    steps = []
    with contextlib.suppress(OSError), open(os.path.join(run.run_dir, "stdout.log"), "rb") as f:
        f.seek(max(0, f.seek(0, os.SEEK_END) - 8192))
        steps = re.findall(rb"global_step=(\d+)", f.read())
    return min(int(steps[-1]), total_steps(run)) if steps else 0


class Progress:
    """The grid's progress line (docs/cluster.md#progress): redrawn every second on a terminal, else every `every` s."""

    def __init__(self, runs, out, every=60.0):
        self.runs = runs
        self.out = out
        self.tty = out.isatty() if hasattr(out, "isatty") else False
        self.every = 1.0 if self.tty else every
        self.t0 = self.last = time.time()
        self.total = sum(total_steps(r) for r in runs)
        self.start = sum(steps_done(r) for r in runs)

    def line(self, finished, running, left, failed):
        done, dt = sum(steps_done(r) for r in self.runs), time.time() - self.t0
        rate = (done - self.start) / dt if dt > 0 else 0.0
        eta = str(datetime.timedelta(seconds=round((self.total - done) / rate))) if rate > 0 else "?"
        share = 100 * done / self.total if self.total else 100.0
        return (f"progress: {finished} finished, {running} running, {left} left, {failed} failed; "
                f"{done} of {self.total} env steps ({share:.0f} %), {rate:.0f} steps/s, ETA {eta}")

    def tick(self, *counts):
        """The progress line, at most every `every` s: redrawn in place on a terminal."""
        if time.time() - self.last >= self.every:
            self.last = time.time()
            self.say(self.line(*counts), end="" if self.tty else "\n")

    def say(self, text, end="\n"):
        """A line (over the redrawn progress line on a terminal)."""
        print("\r\033[K" * self.tty + text, end=end, file=self.out, flush=True)


def run_pool(runs, backend, term_timeout=120.0, out=None, progress_every=60.0):
    """Run the runs on a backend (or N local workers): (failed [(Run, why)], elsewhere, interrupted); or Unseen."""
    out = out or sys.stdout
    backend = LocalBackend(backend, term_timeout) if isinstance(backend, int) else backend
    pending = list(runs)
    running = {}  # future: (Run, start time)
    failed = []
    elsewhere = []
    k = 0
    progress = Progress(runs, out, progress_every)
    old_term = signal.signal(signal.SIGTERM, _interrupt)
    # explicitly: a runner started in the background (nohup, CI) inherits SIGINT as ignored
    old_int = signal.signal(signal.SIGINT, _interrupt)
    try:
        while pending or running:
            while pending and len(running) < backend.capacity():
                run = pending.pop(0)
                running[backend.submit(run)] = (run, time.time())
            time.sleep(0.05)
            for future in [f for f in running if f.done()]:
                run, t0 = running.pop(future)
                try:
                    kind, value = future.result()
                except Exception as e:  # Ray: retries used up, or cancelled
                    kind, value = "error", f"{type(e).__name__}: {''.join(str(e).strip().splitlines()[-1:])}"
                if kind == "unseen":
                    raise Unseen(value)
                k += 1
                if kind == "elsewhere":
                    elsewhere.append(run)
                    progress.say(f"[{k}/{len(runs)}] skip   {run.name} (running elsewhere: pid {value})")
                elif kind == "exit" and value == 0 and run.finished():
                    best = read_json(os.path.join(run.run_dir, "summary.json")).get("best_success_rate")
                    extra = f", best success {best:.2f}" if isinstance(best, (int, float)) else ""
                    progress.say(f"[{k}/{len(runs)}] done   {run.name} ({time.time() - t0:.0f} s{extra})")
                else:
                    why = f"exit code {value}" if value != 0 else "exit code 0 but no summary.json at its last step"
                    why = value if kind == "error" else why
                    failed.append((run, why))
                    progress.say(f"[{k}/{len(runs)}] FAILED {run.name} ({why})")
            progress.tick(k - len(failed) - len(elsewhere), len(running), len(pending), len(failed))
        progress.say(progress.line(k - len(failed) - len(elsewhere), 0, 0, len(failed)))
        return failed, elsewhere, False
    except Unseen:
        backend.stop()
        raise
    except KeyboardInterrupt:
        what = f"sending SIGTERM to {len(running)} running run(s), waiting up to {term_timeout:.0f} s"
        progress.say("")
        print(f"interrupted: {what} for them to checkpoint", file=sys.stderr, flush=True)
        backend.stop()
        print("rerun the same command to resume", file=sys.stderr, flush=True)
        return failed, elsewhere, True
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


# ----------------------------------------------------------------------------- command line


def _count(text):
    value = float(text)
    if value != int(value) or value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive whole number")
    return int(value)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), help="a paper table/figure grid (--list-presets)")
    p.add_argument("--list-presets", action="store_true", help="list the presets with their run counts and exit")
    p.add_argument("--scripts", nargs="+", help="training scripts, relative to --script-dir (default: sac_hier.py)")
    p.add_argument("--env-ids", nargs="+")
    p.add_argument("--configs", nargs="+", help='config labels, e.g. "Baseline [HER]" "HiER+ [HER] [xi=fix 0.25]"')
    p.add_argument("--seeds", nargs="+", type=int, help="default: 1..10")
    p.add_argument("--total-timesteps", type=_count, help="default: 5e5 (smoke: 2000)")
    p.add_argument("--eval-freq", type=_count, help="default: 1e4 (smoke: 1000)")
    p.add_argument("--eval-episodes", type=_count, help="default: 100 (smoke: 5)")
    p.add_argument("--checkpoint-freq", type=_count, help="passed on to the scripts (env steps between checkpoints)")
    p.add_argument("--extra", default="", help='flags for every run: --extra "--learning-starts 500", --extra=--bf16')
    p.add_argument("--workers", type=_count, default=1, help="runs at a time (each on one thread)")
    p.add_argument("--results", help="folder that holds the run folders (required unless --list-presets)")
    p.add_argument("--python", default=sys.executable, help="interpreter of the runs (default: this one)")
    p.add_argument("--script-dir", default=ROOT, help="where the scripts are (default: the project root)")
    p.add_argument("--term-timeout", type=float, default=120.0, help="seconds for SIGTERM-ed runs to checkpoint")
    p.add_argument("--print-commands", action="store_true", help="print a command per unfinished run and nothing else")
    p.add_argument("--dry-run", action="store_true", help="list what would run, resume or be skipped")
    p.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster: auto, host:port, or local (a Ray here)")
    p.add_argument("--ray-retries", type=int, help="tries again of a run whose Ray worker or node died (default 3)")
    p.add_argument("--progress-every", type=float, default=60.0, help="seconds between progress lines (not a tty)")
    p.add_argument("--export", metavar="DEST", help=f"copy {', '.join(EXPORTED)} to DEST/<run>/ (paths machine-free)")
    args = p.parse_args(argv)
    if args.list_presets:
        return p, args
    if not args.results:
        p.error("--results is required")
    if not args.preset and not (args.env_ids and args.configs):
        p.error("give --preset, or --env-ids and --configs")
    if args.ray_retries is not None and (args.ray is None or args.ray_retries < 0):
        p.error("--ray-retries needs --ray and a number >= 0")
    if args.ray is not None and (args.print_commands or args.export):
        p.error("--ray runs the grid: it does not go with --print-commands or --export")
    if args.progress_every <= 0:
        p.error("--progress-every must be > 0 seconds")
    return p, args


def grid_of(args):
    """The preset's grid (or the paper budget) with the given flags on top."""
    grid = PRESETS[args.preset] if args.preset else {"scripts": ["sac_hier.py"], **PAPER_BUDGET}
    keys = ("scripts", "env_ids", "configs", "seeds", "total_timesteps", "eval_freq", "eval_episodes")
    return {k: getattr(args, k) if getattr(args, k) is not None else grid.get(k) for k in keys}


def grid_from_args(args):
    """The runs of the grid of the flags."""
    extra = shlex.split(args.extra)
    return expand(grid_of(args), args.results, args.python, args.script_dir, args.checkpoint_freq, extra)


def alone(run, args):
    """--print-commands: the command of this runner for `run` alone, with absolute paths. Where it is started, it
    reads the run's folder (skips a finished run or one running elsewhere, resumes from a checkpoint), writes
    config.json (with that machine) and runs the script, as this runner does for each run of its grid."""
    grid = grid_of(args)
    argv = [sys.executable, os.path.abspath(__file__), "--scripts", run.script, "--env-ids", run.env_id, "--configs",
            run.config.label, "--seeds", str(run.seed)]
    argv += [f"--{key.replace('_', '-')}={grid[key]}" for key in ("total_timesteps", "eval_freq", "eval_episodes")]
    if args.checkpoint_freq is not None:
        argv.append(f"--checkpoint-freq={args.checkpoint_freq}")
    if args.extra:
        argv.append(f"--extra={args.extra}")  # one token with =: a value that starts with -- stays a value
    argv += ["--python", args.python, "--results", os.path.abspath(args.results), "--term-timeout",
             str(args.term_timeout)]
    return shlex.join(argv)


def list_presets():
    for name, pre in PRESETS.items():
        n = len(expand(pre, "."))
        grid = f"{len(pre['scripts'])} script(s) x {len(pre['env_ids'])} env(s) x {len(pre['configs'])} configs"
        grid += f" x {len(pre['seeds'])} seed(s), {pre['total_timesteps']} steps"
        print(f"{name:9s} {n:4d} runs  {grid}: {pre['description']}")
        for c in pre["configs"]:
            print(f"{'':15s}{c!r:44s} {' '.join(parse_config(c).flags)}")


def ray_backend(args):
    """The RayBackend of --ray, or exit with a one-line error (ray is imported only here: nothing else needs it)."""
    retries = 3 if args.ray_retries is None else args.ray_retries
    try:
        return RayBackend(args.ray, args.results, retries, args.term_timeout, args.workers)
    except ImportError:
        sys.exit("error: --ray needs the ray package: pip install -r benchmarks/requirements.txt")
    except (ConnectionError, RuntimeError, ValueError) as e:
        sys.exit(f"error: --ray {args.ray}: cannot connect ({type(e).__name__}: {e})")


def machine_free(value, results, dest):
    """A JSON value with the results folder's path in every string replaced by dest."""
    if isinstance(value, str):
        return dest + value[len(results):] if value == results or value.startswith(results + os.sep) else value
    if isinstance(value, list):
        return [machine_free(v, results, dest) for v in value]
    if isinstance(value, dict):
        return {k: machine_free(v, results, dest) for k, v in value.items()}
    return value


def evaluations(run_dir):
    """(number of evaluations, last global_step) of a run folder's eval.csv; (0, "none") without one."""
    with contextlib.suppress(OSError), open(os.path.join(run_dir, "eval.csv")) as f:
        rows = list(csv.reader(f))[1:]  # the header is no evaluation
        if rows:
            return len(rows), rows[-1][0]
    return 0, "none"


def export(runs, results, script_dir, dest):
    """--export: each existing run's EXPORTED files into dest/<run name>/, with machine-free paths; a line per run.
    A run without an evaluation yet is skipped; one that has fewer evaluations than its copy in dest (started again:
    its checkpoint was lost) keeps that copy."""
    results = os.path.abspath(results)
    exported = []
    for run in [run for run in runs if os.path.isdir(run.run_dir)]:
        (n, step), (n_dest, step_dest) = evaluations(run.run_dir), evaluations(os.path.join(dest, run.name))
        if n_dest > n:
            print(f"kept {run.name} in {dest}: it has {n_dest} evaluations (to global_step {step_dest}), the run {n}")
            continue
        if n == 0:
            print(f"skipped {run.name}: no evaluation yet")
            continue
        exported.append(run)
        os.makedirs(os.path.join(dest, run.name), exist_ok=True)
        if glob.glob(os.path.join(run.run_dir, "events.out.tfevents.*")):
            scalars.write(scalars.ours(run.run_dir), run.run_dir)
        for name in [f for f in EXPORTED if os.path.exists(os.path.join(run.run_dir, f))]:
            tmp = os.path.join(dest, run.name, name + ".tmp")
            if not name.endswith(".json"):
                shutil.copyfile(os.path.join(run.run_dir, name), tmp)
            else:
                with open(os.path.join(run.run_dir, name)) as f:
                    data = json.load(f)
                if name == "config.json" and data.get("command") and os.path.isabs(data["command"][1]):
                    data["command"][:2] = ["python", os.path.relpath(data["command"][1], os.path.abspath(script_dir))]
                with open(tmp, "w") as f:
                    json.dump(machine_free(data, results, dest), f, indent=2, allow_nan=False)
            os.replace(tmp, os.path.join(dest, run.name, name))
        state = "finished" if run.finished() else "under way"
        print(f"exported {run.name}: last evaluation at global_step {step}, {state}")
    print(f"{len(exported)} of {len(runs)} runs exported to {dest}")


def main(argv=None):
    parser, args = parse_args(argv)
    if args.list_presets:
        list_presets()
        return 0
    try:
        runs = grid_from_args(args)
    except ValueError as e:
        parser.error(str(e))
    if args.export:
        export(runs, args.results, args.script_dir, args.export)
        return 0
    states = {run: run.state() for run in runs}
    for run in runs:  # a run folder made with another command (budget, --extra) than this one
        old = read_json(os.path.join(run.run_dir, "config.json")).get("command")
        if old is not None and run_flags(old) != run_flags(run.command):
            why = "its state is used as it is (a later --stop-at goes on); another budget needs another --results"
            print(f"warning: {run.name} was set up with another command (see its config.json); {why}", file=sys.stderr)
    todo = [run for run in runs if states[run] in ("resume", "fresh")]
    if args.print_commands:  # reads the run folders and writes nothing: each command prepares its run itself
        for run in todo:
            print(alone(run, args))
        return 0
    counts = collections.Counter(states.values())
    plan = (f"{counts['fresh']} to run, {counts['resume']} to resume, {counts['done']} finished (skipped), "
            f"{counts['elsewhere']} running elsewhere (skipped)")
    if args.dry_run:
        for run, state in states.items():
            what = {"done": "skip   ", "elsewhere": "skip   ", "resume": "resume ", "fresh": "run    "}[state]
            note = {"resume": f"  (from {run.checkpoint})", "elsewhere": "  (running elsewhere)"}.get(state, "")
            print(what + run.name + note)
        print(f"{len(runs)} runs: {plan}")
        return 0
    missing = sorted({run.script for run in runs if not os.path.exists(run.script)})
    if missing:
        parser.error("missing script(s): " + ", ".join(missing))
    results = os.path.abspath(args.results)
    backend = LocalBackend(args.workers, args.term_timeout) if args.ray is None else ray_backend(args)
    where = f"Ray at {args.ray}, {backend.capacity()} CPU(s)" if args.ray else f"{args.workers} worker(s)"
    print(f"{len(runs)} runs in {results}: {plan}; {where}", flush=True)
    t0 = time.time()
    try:
        if args.ray is not None and todo:
            backend.check_nodes()
        failed, elsewhere, interrupted = run_pool(todo, backend, args.term_timeout, progress_every=args.progress_every)
    except Unseen as e:
        print(f"error: --results {results} is not visible on node {e}", file=sys.stderr)
        return 1
    finally:
        backend.close()
    if interrupted:
        return 130
    done = (f"{len(todo) - len(failed) - len(elsewhere)} finished, {len(failed)} failed, {counts['done']} skipped, "
            f"{counts['elsewhere'] + len(elsewhere)} running elsewhere")
    print(f"{done} in {time.time() - t0:.0f} s")
    for run, why in failed:
        log = os.path.join(run.run_dir, "stdout.log")
        print(f"\nFAILED {run.name}: {why}; last lines of {log}:\n{log_tail(log)}", end="")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
