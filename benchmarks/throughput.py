"""Speed of sac_hier.py, td3_hier.py and ddpg_hier.py against Stable-Baselines3 SAC + HerReplayBuffer.

    python benchmarks/throughput.py --quick    # ~12 min; python benchmarks/throughput.py: ~40 min (--out: the JSON)

What it runs, the two modes (all-cores, two-runs) and how steps/s and ms per update are measured: docs/speed.md.
"""

import argparse
import datetime
import json
import os
import platform
import pstats
import re
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV_ID, LEARNING_STARTS, LOG_FREQ, SB3_GRADIENT_STEPS = "PandaSlide-v3", 1000, 250, 50
PROGRAMS = {"sac": ("sac_hier.py", []), "sac-bf16": ("sac_hier.py", ["--bf16"]), "td3": ("td3_hier.py", []),
            "ddpg": ("ddpg_hier.py", []), "sb3": ("benchmarks/sb3_sac_her.py", [])}  # name: (program, extra flags)
UPDATE_FUNCTION = {"sb3": ("train", os.path.join("stable_baselines3", "sac", "sac.py"))}  # else ("update", script)
MODES = {"all-cores": (1, len(os.sched_getaffinity(0))), "two-runs": (2, 1)}  # mode: (runs at once, threads each)


def command(name, steps, threads, runs_dir):
    """The command line of one run of ``name`` with ``steps`` env steps after the random ones."""
    total = LEARNING_STARTS + steps
    flags = ["--env-id", ENV_ID, "--total-timesteps", str(total), "--log-freq", str(LOG_FREQ), "--threads",
             str(threads)]
    if name != "sb3":  # one evaluation episode, at the end, after the measured windows
        flags += ["--hier", "--ise", "self-paced", "--learning-starts", str(LEARNING_STARTS), "--eval-freq",
                  str(total), "--eval-episodes", "1", "--checkpoint-freq", "0", "--runs-dir", runs_dir]
    return [os.path.join(ROOT, PROGRAMS[name][0]), *flags, *PROGRAMS[name][1]]


def run(name, steps, mode, profile=None):
    """Steps/s of ``name`` once learning has started, summed over the runs of ``mode`` (one run if ``profile``)."""
    copies, threads = (1, MODES[mode][1]) if profile else MODES[mode]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONUNBUFFERED="1")
    profiler = ["-m", "cProfile", "-o", profile] if profile else []
    with tempfile.TemporaryDirectory() as tmp:
        cmds = [[sys.executable, *profiler, *command(name, steps, threads, os.path.join(tmp, str(i)))]
                for i in range(copies)]
        procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp, env=env)
                 for c in cmds]
        outs = [p.communicate(timeout=600 + steps)[0] for p in procs]
    total = 0.0
    for cmd, proc, out in zip(cmds, procs, outs):
        progress = re.findall(r"global_step=(\d+) .*?SPS=(\d+)", out)  # ours: charts/SPS=
        windows = [int(v) for s, v in progress if int(s) > LEARNING_STARTS + LOG_FREQ]  # learning in all the window
        if proc.returncode != 0 or not windows or min(windows) <= 0:
            sys.exit(f"{name} failed (exit {proc.returncode}): {' '.join(cmd)}\n{out[-3000:]}")
        total += len(windows) / sum(1 / v for v in windows)  # steps/s over the windows together
    return total


def update_ms(name, profile):
    """Cumulative ms per call of the program's update function in a cProfile output."""
    func, file = UPDATE_FUNCTION.get(name, ("update", PROGRAMS[name][0]))
    for (path, _, fname), (calls, _, _, cumtime, _) in pstats.Stats(profile).stats.items():
        if fname == func and path.endswith(file):
            return 1e3 * cumtime / calls / (SB3_GRADIENT_STEPS if name == "sb3" else 1)
    sys.exit(f"{name}: no function {func} of {file} in {profile}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="sanity run: 750 steps per run, 2 rounds")
    p.add_argument("--steps", type=int, help="env steps after the random ones per run (default 3000, quick 750)")
    p.add_argument("--repeats", type=int, help="rounds of plain runs per mode (default 3, quick 2)")
    p.add_argument("--modes", nargs="+", choices=list(MODES), default=list(MODES), help="default: both")
    p.add_argument("--programs", nargs="+", choices=list(PROGRAMS), default=list(PROGRAMS), help="default: all")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "throughput.json"))
    a = p.parse_args(argv)
    steps = a.steps or (750 if a.quick else 3000)
    repeats = a.repeats or (2 if a.quick else 3)
    names = a.programs
    sps, ms = {m: {n: [] for n in names} for m in a.modes}, {}
    for mode in a.modes:
        for r in range(repeats):
            for name in names:
                sps[mode][name].append(run(name, steps, mode))
                print(f"{mode} round {r + 1}/{repeats} {name}: {sps[mode][name][-1]:.1f} steps/s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            run(name, steps, "all-cores", profile=os.path.join(tmp, f"{name}.prof"))
            ms[name] = update_ms(name, os.path.join(tmp, f"{name}.prof"))
            print(f"cProfile {name}: {ms[name]:.2f} ms per update", flush=True)
    median = {m: {n: statistics.median(v) for n, v in by_name.items()} for m, by_name in sps.items()}
    result = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": " ".join(["python", "benchmarks/throughput.py", *(argv if argv is not None else sys.argv[1:])]),
        "machine": {"python": platform.python_version(), "cores": len(os.sched_getaffinity(0))},
        "config": {"env_id": ENV_ID, "flags": "--hier --ise self-paced", "steps": steps, "rounds": repeats,
                   "modes": {m: dict(zip(("runs_at_once", "threads_each"), MODES[m])) for m in a.modes}},
        "steps_per_s": {m: {n: {"median": median[m][n], "runs": v} for n, v in sps[m].items()} for m in a.modes},
        "update_ms_cprofile": ms,
        "vs_sb3": {m: {n: median[m][n] / median[m]["sb3"] for n in names} for m in a.modes} if "sb3" in names else {},
    }
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(result, f, indent=2, allow_nan=False)
    print("\n| program | " + " | ".join(f"{m}: steps/s (x SB3)" for m in a.modes) + " | update, ms (cProfile) |")
    print("|---|" + "---|" * (len(a.modes) + 1))
    for n in names:
        cells = [f"{median[m][n]:.1f}" + (f" ({result['vs_sb3'][m][n]:.2f}x)" if result["vs_sb3"] else "")
                 for m in a.modes]
        print(f"| {' '.join([PROGRAMS[n][0], *PROGRAMS[n][1]])} | " + " | ".join(cells) + f" | {ms[n]:.2f} |")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
