"""Speed of sac_hier.py, td3_hier.py and ddpg_hier.py against Stable-Baselines3 SAC + HerReplayBuffer and the
authors' code, as steps/s and as a share of this machine's floor.

    python benchmarks/throughput.py --quick    # ~15 min; python benchmarks/throughput.py: ~60 min (--out: the JSON)
    python benchmarks/throughput.py --sharing  # ~25 min: the thread default when runs or other processes share cores

What it runs (all-cores and two-runs modes; --sharing's scenarios and settings), how steps/s are measured and what
the floor is: docs/speed.md.
"""

import argparse
import datetime
import json
import os
import platform
import re
import runpy
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from unittest import mock

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV_ID, LEARNING_STARTS, LOG_FREQ = "PandaSlide-v3", 1000, 250
PROGRAMS = {"sac": ("sac_hier.py", []), "sac-bf16": ("sac_hier.py", ["--bf16"]), "td3": ("td3_hier.py", []),
            "ddpg": ("ddpg_hier.py", []), "sb3": ("benchmarks/sb3_sac_her.py", []),
            "authors": ("main.py", [])}  # name: (program, extra flags); the authors' code runs with --authors-config
MODES = {"all-cores": (1, len(os.sched_getaffinity(0))), "two-runs": (2, 1)}  # mode: (runs at once, threads each)
SAC_FP32 = ("sac", "sb3", "authors")  # the programs the floor bounds: the same fp32 SAC update
GEMMS = {"aten.mm.default", "aten.addmm.default", "aten.bmm.default", "aten.baddbmm.default"}
AUTHORS_RANDOM_STEPS = 1001  # their start_steps: t = 0..1000 act at random
CORES = len(os.sched_getaffinity(0))
SHARING = {  # --sharing: how each sac_hier.py run starts, (flags, environment); no OMP_/MKL_NUM_THREADS, as users run
    "default": ([], {}),  # the scripts' default, --threads 0
    "threads-1": (["--threads", "1"], {}),
    "threads-all": (["--threads", str(CORES)], {}),  # every core, always: the default before the idle-core rule
    "passive": (["--threads", str(CORES)], {"OMP_WAIT_POLICY": "PASSIVE"}),  # OpenMP threads sleep, never spin
    "omp-dynamic": (["--threads", str(CORES)], {"OMP_DYNAMIC": "true"}),  # OpenMP's own adjustment to the load
}
SCENARIOS = {"alone": 1, "together": 2, "staggered": 2, "busy": 1}  # scenario: runs of sac_hier.py
STAGGER_S = 60  # staggered: the second run starts this long after the first; busy: beside `while True: pass`
TARGETS = {"alone": ("threads-all", 0.95), "together": ("threads-1", 0.90), "busy": ("threads-1", 0.80)}
TQDM = re.compile(r"\| (\d+)/\d+ \[(?:(\d+):)?(\d+):(\d+)<")  # their progress bar: "| t/T [h:mm:ss<" or "[mm:ss<"


def command(name, steps, threads, runs_dir, authors=None, log_freq=LOG_FREQ):
    """The command line of one run of ``name`` with ``steps`` env steps after the random ones (threads None: no
    --threads flag, the program's default)."""
    if name == "authors":
        return [authors[0], "main.py", "--config", os.path.basename(authors[1]), "--hwid", "0"]
    total = LEARNING_STARTS + steps
    flags = ["--env-id", ENV_ID, "--total-timesteps", str(total), "--log-freq", str(log_freq)]
    if threads is not None:
        flags += ["--threads", str(threads)]
    if name != "sb3":  # one evaluation episode, at the end, after the measured windows
        flags += ["--hier", "--ise", "self-paced", "--learning-starts", str(LEARNING_STARTS), "--eval-freq",
                  str(total), "--eval-episodes", "1", "--checkpoint-freq", "0", "--runs-dir", runs_dir]
    return [sys.executable, os.path.join(ROOT, PROGRAMS[name][0]), *flags, *PROGRAMS[name][1]]


def windows(name, out, steps):
    """Steps/s of each progress window of a run's output once learning has started, its first window left out."""
    if name != "authors":  # ours and sb3_sac_her.py print global_step=N ... SPS=S every LOG_FREQ steps
        return [int(v) for s, v in re.findall(r"global_step=(\d+) .*?SPS=(\d+)", out)
                if int(s) > LEARNING_STARTS + LOG_FREQ]
    marks = [(int(n), 3600 * int(h or 0) + 60 * int(m) + int(s)) for n, h, m, s in TQDM.findall(out)]
    marks = [(n, s) for n, s in marks if n >= AUTHORS_RANDOM_STEPS + LOG_FREQ]  # tqdm's elapsed: whole seconds
    if len(marks) < 2 or marks[-1][0] < AUTHORS_RANDOM_STEPS + steps - 100 or marks[-1][1] == marks[0][1]:
        return []  # not to the end: their bar prints about every 50 steps
    return [(marks[-1][0] - marks[0][0]) / (marks[-1][1] - marks[0][1])]


def run(name, steps, mode, authors=None):
    """Steps/s of ``name`` once learning has started, summed over the runs of ``mode``."""
    copies, threads = MODES[mode]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONUNBUFFERED="1")
    if name == "authors":  # stop.patch's HIER_STOP_AT ends their run there
        env["HIER_STOP_AT"] = str(AUTHORS_RANDOM_STEPS + steps)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.path.dirname(os.path.abspath(authors[1])) if name == "authors" else tmp
        cmds = [command(name, steps, threads, os.path.join(tmp, str(i)), authors) for i in range(copies)]
        procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd, env=env)
                 for c in cmds]
        outs = [p.communicate(timeout=600 + steps)[0] for p in procs]
    total = 0.0
    for cmd, proc, out in zip(cmds, procs, outs):
        sps = windows(name, out.replace("\r", "\n"), steps)
        failed = proc.returncode != 0 and name != "authors"  # theirs fails in logger.tb_close when stopped this early
        if failed or not sps or min(sps) <= 0:
            sys.exit(f"{name} failed (exit {proc.returncode}): {' '.join(cmd)}\n{out[-3000:]}")
        total += len(sps) / sum(1 / v for v in sps)  # steps/s over the windows together
    return total


def rate(marks, t0, t1):
    """Steps/s of one run between t0 and t1 from its (time, global_step, threads) marks, how many it rests on, and the
    threads of those phases; with fewer than two marks inside, the bound one more phase gives (steps/s below it)."""
    inside = [(t, step, n) for t, step, n in marks if t0 <= t <= t1]
    threads = [n for _, _, n in inside]
    if len(inside) < 2:
        return 50 / (t1 - t0), len(inside), threads
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0]), len(inside), threads


def shared_run(setting, scenario, window):
    """Steps/s of each sac_hier.py run of ``scenario``, started as ``setting`` says, over ``window`` seconds in which
    all of them are learning. Each logs every update phase (50 steps); its marks are the times its lines arrive."""
    flags, extra = SHARING[setting]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(extra, PYTHONUNBUFFERED="1")
    runs, others = [], []  # runs: (process, marks)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            if scenario == "busy":
                others.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
            for i in range(SCENARIOS[scenario]):
                if i == 1 and scenario == "staggered":
                    time.sleep(STAGGER_S)
                cmd = command("sac", 10**6, None, os.path.join(tmp, str(i)), log_freq=50) + flags
                proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
                marks = []
                threading.Thread(target=read_marks, args=(proc.stdout, marks), daemon=True).start()
                runs.append((proc, marks))
            deadline = time.monotonic() + 900
            while not all(marks and marks[-1][1] > LEARNING_STARTS for _, marks in runs):  # all past an update phase
                if time.monotonic() > deadline or any(proc.poll() is not None for proc, _ in runs):
                    sys.exit(f"--sharing {setting} {scenario}: a run ended or did not start learning")
                time.sleep(0.2)
            t0 = time.monotonic()
            time.sleep(window)
            t1 = time.monotonic()
        finally:
            for proc in [p for p, _ in runs] + others:
                proc.kill()
                proc.wait()
    return [rate(marks, t0, t1) for _, marks in runs]


def read_marks(stream, marks):
    for line in stream:
        found = re.match(r"global_step=(\d+) .*charts/threads=(\d+)", line)
        if found:
            marks.append((time.monotonic(), int(found.group(1)), int(found.group(2))))


def sharing(settings, scenarios, window, rounds):
    """--sharing: each scenario's runs with each setting, alternated in each round; steps/s per run, the machine's
    total (median over the rounds), and the targets: the default against the setting each is measured against."""
    out = {}
    for scenario in scenarios:
        out[scenario] = {setting: {"rounds": []} for setting in settings}
        for r in range(rounds):
            for setting in settings:
                got = shared_run(setting, scenario, window)
                runs = [rate for rate, _, _ in got]
                threads = [{n: used.count(n) for n in sorted(set(used))} for _, _, used in got]  # phases per count
                out[scenario][setting]["rounds"].append({"runs": runs, "total": sum(runs), "marks_in_window": [
                    n for _, n, _ in got], "threads_of_the_phases": threads})
                print(f"{scenario} {setting} round {r + 1}/{rounds}: {' + '.join(f'{x:.1f}' for x in runs)} steps/s,"
                      f" threads {threads}", flush=True)
        for setting in settings:
            out[scenario][setting]["total"] = statistics.median(x["total"] for x in out[scenario][setting]["rounds"])
    targets = {}
    for scenario, (against, goal) in TARGETS.items():
        if scenario in out and {"default", against} <= set(out[scenario]):
            ratio = out[scenario]["default"]["total"] / out[scenario][against]["total"]
            targets[scenario] = {"default / " + against: ratio, "target": goal, "met": ratio >= goal}
    return out, targets


def sharing_table(result):
    """The markdown table of a --sharing JSON: per scenario and setting the machine's total steps/s (median over the
    rounds) with each run's rates, and the target of the default."""
    settings = list(result["config"]["settings"])
    lines = ["| scenario | " + " | ".join(f"`{s}`" for s in settings) + " | default / reference (target) |",
             "|---|" + "---|" * (len(settings) + 1)]
    for scenario, by_setting in result["steps_per_s"].items():
        cells = []
        for setting in settings:
            rounds = by_setting[setting]["rounds"]
            each = "; ".join(" + ".join(f"{x:.1f}" for x in r["runs"]) for r in rounds)
            cells.append(f"{by_setting[setting]['total']:.1f} ({each})")
        target = result["targets"].get(scenario)
        ratio = "-" if target is None else ", ".join(
            f"{v:.0%} of `{k.split(' / ')[1]}` (>= {target['target']:.0%}: {'met' if target['met'] else 'not met'})"
            for k, v in target.items() if " / " in k)
        lines.append(f"| {scenario} ({result['config']['scenarios'][scenario]} run(s)) | " + " | ".join(cells)
                     + f" | {ratio} |")
    return "\n".join(lines)


def op_s_per_step(threads, steps=400):
    """Seconds per env step in sac_hier.py's fp32 matrix products (its update, 50 updates every 50 steps, and its
    acting forward pass) and in its other torch ops, each op timed as a short in-process run dispatches it."""
    from torch.utils._python_dispatch import TorchDispatchMode

    spent = {"gemm": 0.0, "other": 0.0}

    class TimeOps(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            start = time.perf_counter()
            out = func(*args, **(kwargs or {}))
            spent["gemm" if str(func) in GEMMS else "other"] += time.perf_counter() - start
            return out

    with tempfile.TemporaryDirectory() as tmp:
        argv = [PROGRAMS["sac"][0], "--env-id", ENV_ID, "--hier", "--ise", "self-paced", "--total-timesteps",
                str(steps), "--random-steps", "0", "--learning-starts", "0", "--eval-freq", str(10 * steps),
                "--checkpoint-freq", "0", "--runs-dir", tmp, "--log-freq", str(steps), "--threads", str(threads),
                "--no-progress-bar"]  # acts and updates from the first step (and one evaluation at the end)
        as_run = mock.patch.multiple(sys, argv=argv, path=[ROOT, *sys.path])  # as `python sac_hier.py ...` runs it
        with as_run, TimeOps():
            runpy.run_path(os.path.join(ROOT, argv[0]), run_name="__main__")
    return {k: v / steps for k, v in spent.items()}


def env_s_per_step(steps=2000):
    """Seconds per PandaSlide-v3 step with uniform random actions, resets included (PyBullet: one thread)."""
    import gymnasium as gym
    import panda_gym  # noqa: F401  registers the Panda envs

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed / steps


def floor(modes):
    """Each mode's floor: the steps/s of its runs together if a step took only the matrix products of a SAC update
    and of acting, at their exact shapes and thread count, plus one env step. Nothing else a run does counts (Python,
    elementwise ops, Adam, replay, HER), so no program reaches it. The other torch ops' time is recorded beside it,
    an upper bound: timing each op from Python adds a call to each."""
    env_s = env_s_per_step()
    out = {}
    for mode in modes:
        copies, threads = MODES[mode]
        ops = op_s_per_step(threads)
        out[mode] = {"steps_per_s": copies / (ops["gemm"] + env_s), "gemm_ms_per_step": 1e3 * ops["gemm"],
                     "env_ms_per_step": 1e3 * env_s, "other_torch_ops_ms_per_step": 1e3 * ops["other"]}
    return out


def machine():
    """The CPU model and its vector flags, the BLAS torch uses and the thread settings."""
    import torch
    from run import cpu_info  # benchmarks/run.py: the one reader of /proc/cpuinfo

    cpu = cpu_info()
    flags = cpu.get("flags", "").split()
    blas = re.search(r"BLAS_INFO=(\w+)", torch.__config__.show())
    return {
        "python": platform.python_version(),
        "cores": len(os.sched_getaffinity(0)),
        "cpu": cpu.get("model name"),
        "mhz": cpu.get("cpu MHz"),
        "flags": {f: f in flags for f in ("avx2", "avx512f", "avx512_bf16", "amx_tile")},
        "torch": torch.__version__,
        "blas": blas.group(1) if blas else None,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "KMP_BLOCKTIME",
                                               "OMP_WAIT_POLICY")},
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="sanity run: 750 steps per run, 2 rounds")
    p.add_argument("--steps", type=int, help="env steps after the random ones per run (default 3000, quick 750)")
    p.add_argument("--repeats", type=int, help="rounds of plain runs per mode (default 3, quick 2)")
    p.add_argument("--modes", nargs="+", choices=list(MODES), default=list(MODES), help="default: both")
    p.add_argument("--programs", nargs="+", choices=list(PROGRAMS), help="default: all (authors with --authors-config)")
    p.add_argument("--authors-config", help="a PandaSlide-v3 HiER+ [HER] config.yaml in the authors' code folder")
    p.add_argument("--authors-python", default=sys.executable, help="the python of the authors' code's venv")
    p.add_argument("--sharing", action="store_true", help="the thread default when cores are shared (its own JSON)")
    p.add_argument("--settings", nargs="+", choices=list(SHARING), default=list(SHARING), help="--sharing: the starts")
    p.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS), help="--sharing")
    p.add_argument("--window", type=float, default=40, help="--sharing: seconds measured while every run learns")
    p.add_argument("--rounds", type=int, default=1, help="--sharing: rounds of each scenario (the median is scored)")
    p.add_argument("--out", help="the JSON (default: results/throughput.json, --sharing: throughput_sharing.json)")
    given = argv if argv is not None else sys.argv[1:]
    a = p.parse_args(given)
    a.out = a.out or os.path.join(ROOT, "benchmarks", "results", "throughput_sharing.json" if a.sharing else
                                  "throughput.json")
    shown = {a.authors_config: f"<authors' code>/{os.path.basename(a.authors_config or '')}",
             a.authors_python: "<venv>/bin/python"}  # no path of this machine in the JSON
    head = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"), "machine": machine(),
            "command": " ".join(["python", "benchmarks/throughput.py", *map(shown.get, given, given)])}
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    if a.sharing:
        per_scenario, targets = sharing(a.settings, a.scenarios, a.window, a.rounds)
        result = {**head, "config": {"env_id": ENV_ID, "flags": "--hier --ise self-paced", "window_s": a.window,
                                     "rounds": a.rounds, "stagger_s": STAGGER_S,
                                     "settings": {k: SHARING[k] for k in a.settings},
                                     "scenarios": {k: SCENARIOS[k] for k in a.scenarios}},
                  "steps_per_s": per_scenario, "targets": targets}
        with open(a.out, "w") as f:
            json.dump(result, f, indent=2, allow_nan=False)
        print(sharing_table(result), f"wrote {a.out}", sep="\n")
        return
    names = a.programs or [n for n in PROGRAMS if n != "authors" or a.authors_config]
    if "authors" in names and not (a.authors_config and os.path.isfile(a.authors_config)):
        p.error(f"--programs authors needs --authors-config, an existing file (got {a.authors_config!r})")
    authors = (a.authors_python, a.authors_config)
    steps = a.steps or (750 if a.quick else 3000)
    repeats = a.repeats or (2 if a.quick else 3)
    sps = {m: {n: [] for n in names} for m in a.modes}
    for mode in a.modes:
        for r in range(repeats):
            for name in names:
                sps[mode][name].append(run(name, steps, mode, authors))
                print(f"{mode} round {r + 1}/{repeats} {name}: {sps[mode][name][-1]:.1f} steps/s", flush=True)
    bound = floor(a.modes)
    median = {m: {n: statistics.median(v) for n, v in by_name.items()} for m, by_name in sps.items()}
    share = {m: {n: median[m][n] / bound[m]["steps_per_s"] if n in SAC_FP32 else None for n in names}
             for m in a.modes}  # TD3, DDPG and bf16 do other products: no share
    result = {
        **head, "config": {"env_id": ENV_ID, "flags": "--hier --ise self-paced", "steps": steps, "rounds": repeats,
                   "modes": {m: dict(zip(("runs_at_once", "threads_each"), MODES[m])) for m in a.modes}},
        "floor": bound,
        "steps_per_s": {m: {n: {"median": median[m][n], "runs": v} for n, v in sps[m].items()} for m in a.modes},
        "share_of_floor": share,
        "vs_sb3": {m: {n: median[m][n] / median[m]["sb3"] for n in names} for m in a.modes} if "sb3" in names else {},
    }
    with open(a.out, "w") as f:
        json.dump(result, f, indent=2, allow_nan=False)
    print("\n| program | " + " | ".join(f"{m}: steps/s (share of floor, x SB3)" for m in a.modes) + " |")
    print("|---|" + "---|" * len(a.modes))
    for n in names:
        cells = []
        for m in a.modes:
            share_text = "-" if share[m][n] is None else f"{share[m][n]:.0%}"
            sb3_text = f", {result['vs_sb3'][m][n]:.2f}x" if "sb3" in names else ""
            cells.append(f"{median[m][n]:.1f} ({share_text}{sb3_text})")
        print(f"| {' '.join([PROGRAMS[n][0], *PROGRAMS[n][1]])} | " + " | ".join(cells) + " |")
    cells = [f"{b['steps_per_s']:.1f} (GEMMs {b['gemm_ms_per_step']:.1f} ms + env {b['env_ms_per_step']:.2f} ms; "
             f"other ops {b['other_torch_ops_ms_per_step']:.1f} ms)" for b in bound.values()]
    print("| floor | " + " | ".join(cells) + " |")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
