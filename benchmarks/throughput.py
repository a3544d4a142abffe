"""Speed of sac_hier.py, td3_hier.py and ddpg_hier.py against Stable-Baselines3 SAC + HerReplayBuffer.

    python benchmarks/throughput.py --quick              # ~3 min sanity run
    python benchmarks/throughput.py --threads 2          # ~10 min; --out benchmarks/results/throughput.json

The paper's configuration on PandaSlide-v3: HiER+ [HER] (``--hier --ise self-paced`` on the scripts' defaults:
3x256 MLPs, batch 256, 50 updates every 50 env steps), 1000 random steps first, then learning; SB3 with the same
hyperparameters (benchmarks/sb3_sac_her.py). Every measurement runs the real programs as subprocesses, in rounds
(sac, sb3, td3, ddpg, sac, ...) so that machine drift cancels; medians are reported.

* whole-loop steps/s: from the programs' own ``SPS=`` progress lines once learning has started;
* ms per gradient update: a run under ``python -m cProfile``, then pstats' cumulative time per call of the
  script's inner function ``update`` (SB3: of ``SAC.train``, divided by its 50 gradient steps). cProfile adds a
  little time to every Python call, so these are upper bounds, comparable between the programs.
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
PROGRAMS = {"sac": "sac_hier.py", "sb3": "benchmarks/sb3_sac_her.py", "td3": "td3_hier.py", "ddpg": "ddpg_hier.py"}
UPDATE_FUNCTION = {"sb3": ("train", os.path.join("stable_baselines3", "sac", "sac.py"))}  # else ("update", script)


def command(name, steps, threads, runs_dir):
    """The command line of one run of ``name`` with ``steps`` env steps after the random ones."""
    total = LEARNING_STARTS + steps
    flags = [
        "--env-id",
        ENV_ID,
        "--total-timesteps",
        str(total),
        "--log-freq",
        str(LOG_FREQ),
        "--threads",
        str(threads),
    ]
    if name != "sb3":
        flags += ["--hier", "--ise", "self-paced", "--learning-starts", str(LEARNING_STARTS), "--eval-freq"]
        flags += [str(total + 1), "--checkpoint-freq", "0", "--runs-dir", runs_dir]
    return [os.path.join(ROOT, PROGRAMS[name]), *flags]


def run(name, steps, threads, profile=None):
    """Run ``name`` once (under cProfile into ``profile`` if given); its steps/s once learning has started."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONUNBUFFERED="1")
    with tempfile.TemporaryDirectory() as tmp:
        profiler = ["-m", "cProfile", "-o", profile] if profile else []
        cmd = [sys.executable, *profiler, *command(name, steps, threads, tmp)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, env=env, timeout=600 + steps)
    progress = re.findall(r"global_step=(\d+) .*?SPS=(\d+)", proc.stdout)  # ours: charts/SPS=
    windows = [int(v) for s, v in progress if int(s) > LEARNING_STARTS + LOG_FREQ]  # learning in all the window
    if proc.returncode != 0 or not windows or min(windows) <= 0:
        sys.exit(f"{name} failed (exit {proc.returncode}): {' '.join(cmd)}\n{(proc.stdout + proc.stderr)[-3000:]}")
    return len(windows) / sum(1 / v for v in windows)  # steps/s over the windows together


def update_ms(name, profile):
    """Cumulative ms per call of the program's update function in a cProfile output."""
    func, file = UPDATE_FUNCTION.get(name, ("update", PROGRAMS[name]))
    for (path, _, fname), (calls, _, _, cumtime, _) in pstats.Stats(profile).stats.items():
        if fname == func and path.endswith(file):
            return 1e3 * cumtime / calls / (SB3_GRADIENT_STEPS if name == "sb3" else 1)
    sys.exit(f"{name}: no function {func} of {file} in {profile}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="sanity run: 750 steps per run, 2 rounds")
    p.add_argument("--steps", type=int, help="env steps after the random ones per run (default 3000, quick 750)")
    p.add_argument("--repeats", type=int, help="rounds of plain runs (default 3, quick 2)")
    p.add_argument("--threads", type=int, default=1, help="torch / OpenMP threads of every run (default 1)")
    p.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "throughput.json"))
    a = p.parse_args(argv)
    steps = a.steps or (750 if a.quick else 3000)
    repeats = a.repeats or (2 if a.quick else 3)
    names = [n for n in PROGRAMS if not (a.no_sb3 and n == "sb3")]
    sps, ms = {n: [] for n in names}, {}
    for r in range(repeats):
        for name in names:
            sps[name].append(run(name, steps, a.threads))
            print(f"round {r + 1}/{repeats} {name}: {sps[name][-1]:.1f} steps/s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            run(name, steps, a.threads, profile=os.path.join(tmp, f"{name}.prof"))
            ms[name] = update_ms(name, os.path.join(tmp, f"{name}.prof"))
            print(f"cProfile {name}: {ms[name]:.2f} ms per update", flush=True)
    result = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": " ".join(["python", "benchmarks/throughput.py", *(argv if argv is not None else sys.argv[1:])]),
        "machine": {"python": platform.python_version(), "cores": len(os.sched_getaffinity(0)), "threads": a.threads},
        "config": {"env_id": ENV_ID, "flags": "--hier --ise self-paced", "steps": steps, "rounds": repeats},
        "steps_per_s": {n: {"median": statistics.median(v), "runs": v} for n, v in sps.items()},
        "update_ms_cprofile": ms,
    }
    if "sb3" in names:
        result["sac_vs_sb3"] = result["steps_per_s"]["sac"]["median"] / result["steps_per_s"]["sb3"]["median"]
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(result, f, indent=2, allow_nan=False)
    print("\n| program | whole loop, steps/s (median) | update, ms (cProfile) |\n|---|---|---|")
    for n in names:
        print(f"| {PROGRAMS[n]} | {result['steps_per_s'][n]['median']:.1f} | {ms[n]:.2f} |")
    if "sb3" in names:
        print(f"\nsac_hier.py / SB3 SAC: {result['sac_vs_sb3']:.2f}x; wrote {a.out}")


if __name__ == "__main__":
    main()
