"""Speed benchmark of the HiER / HiER+ scripts on PandaSlide-v3 with the paper configuration.

    python benchmarks/throughput.py                 # full run, ~12-18 min on 2 cores
    python benchmarks/throughput.py --quick         # sanity run, ~3-4 min
    python benchmarks/throughput.py --steps 3000 --repeats 3 --threads 2 --out benchmarks/results/throughput.json

Configuration: the scripts' defaults (3x256 MLPs, batch 256, 50 updates every 50 env steps = one update per
env step, HER final k=4, HiER predefined lambda, fixed xi 0.5) plus ``--hier --ise self-paced`` (HiER+ [HER]).

What it measures, each in its own subprocess (so one measurement's memory and threads never leak into the next):

1. ``env``: env-only steps/s with uniform-random actions, resets included (plain ``gym.make`` and the
   E2H-ISE-wrapped training env the scripts build).
2. ``updates``: ms per gradient update of SAC, TD3 and DDPG. The *real* ``update()`` closure of each script is
   executed: the script's source is parsed, and everything up to the training loop (``for global_step in ...``),
   i.e. the module plus the start of its ``__main__`` block, runs unchanged, building the networks, the fused
   Adam optimizers, the buffers, the thread count and ``set_flush_denormal`` exactly as a training run does.
   The loop then runs for the 1000 random steps that fill the buffers, and the benchmark calls the script's own
   ``update(to_torch(batch))`` on batches from the script's own ``buffers.sample_mixed``; agents are timed in
   alternating blocks. Against the compute floor: the matmuls one update executes (listed per pass, see
   ``update_matmuls``), each timed alone with ``torch.addmm``/``mm``/``baddbmm``/``bmm`` at its real shape and
   layout in the same process and thread count, summed. Also: a torch.profiler table of 50 SAC updates.
3. whole-loop steps/s of ``sac_hier.py``, ``td3_hier.py``, ``ddpg_hier.py`` run as plain subprocesses (no
   harness), from their own ``SPS=`` progress lines after learning starts.
4. whole-loop steps/s of Stable-Baselines3 SAC + HerReplayBuffer with the same hyperparameters (timestamps from
   a callback, from the end of step 1000 to the end of training). Runs are alternated in rounds
   (sac, sb3, td3, ddpg, sac, sb3, ...) so that machine drift cancels; medians are reported.
5. ``per``: ``PrioritizedReplayBuffer`` sample + priority update of a batch of 256 at N = 1e6.
6. ``memory``: peak RSS of a process that builds what ``sac_hier.py --per --hier --ise self-paced`` builds and
   fills B_ser (PER) and B_hier to 1e6 rows each with ``add()``; and the peak RSS of a plain short run.

Profiles (written next to ``--out``): ``profile_sac_update.txt`` (torch.profiler, 50 SAC updates) and
``profile_sac_loop.txt`` (the SAC loop after learning starts: a low-overhead per-call timing of the real loop,
split into env / actor forward / bookkeeping / updates, then cProfile of a second run).
"""

from __future__ import annotations

import argparse
import ast
import datetime
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
import types

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV_ID = "PandaSlide-v3"
SCRIPTS = {"sac": "sac_hier.py", "td3": "td3_hier.py", "ddpg": "ddpg_hier.py"}
PAPER_FLAGS = ["--env-id", ENV_ID, "--hier", "--ise", "self-paced"]  # HiER+ [HER] on top of the defaults
LEARNING_STARTS = 1000
LOG_FREQ = 250  # progress-line period of the whole-loop runs; --steps is rounded up to a multiple of it
TARGETS = {"sac_vs_sb3": 3.0, "update_vs_floor": 2.0, "per_ms": 1.0, "rss_gib": 2.0}


# --------------------------------------------------------------------------------------------- small helpers
def median(xs):
    return float(statistics.median(xs)) if xs else float("nan")


def quantile(xs, q):
    if not xs:
        return float("nan")
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    return float(s[lo] + (s[hi] - s[lo]) * (pos - lo))


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_flags():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return sorted(f for f in flags if f.startswith(("avx512", "amx", "avx2", "fma")))
    except OSError:
        pass
    return []


def child_env(threads):
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), PYTHONUNBUFFERED="1")
    return env


def spawn(cmd, log_path, timeout, threads, cwd=ROOT):
    """Run cmd with stdout+stderr into log_path; return (exit code, its own rusage, wall s).
    os.wait4 gives the rusage of exactly this child (ru_maxrss: its peak RSS in KiB)."""
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=cwd, env=child_env(threads))
        deadline = time.monotonic() + timeout
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                p.kill()
                pid, status, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.1)
        p.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
    return p.returncode, ru, time.perf_counter() - t0


def tail(path, n=25):
    try:
        with open(path) as f:
            return "".join(f.readlines()[-n:])
    except OSError:
        return ""


def run_child(task, cfg, threads, timeout):
    """This file in child mode: `--child TASK --child-cfg JSON`; the child writes its result as JSON."""
    with tempfile.TemporaryDirectory(prefix=f"throughput_{task}_") as tmp:
        out = os.path.join(tmp, "result.json")
        cfg = {**cfg, "out": out, "tmp": tmp, "threads": threads}
        cmd = [sys.executable, os.path.abspath(__file__), "--child", task, "--child-cfg", json.dumps(cfg)]
        log = os.path.join(tmp, "log.txt")
        rc, ru, wall = spawn(cmd, log, timeout, threads)
        if rc != 0 or not os.path.exists(out):
            print(f"  [{task}] FAILED (exit {rc}):\n{tail(log)}", flush=True)
            return {"error": f"exit {rc}", "log_tail": tail(log)}
        with open(out) as f:
            res = json.load(f)
        res["child_wall_s"] = wall
        res["child_maxrss_gib"] = ru.ru_maxrss / 2**20
        return res


# ------------------------------------------------------------------- executing a script up to its training loop
def _is_main_guard(test):
    return (isinstance(test, ast.Compare) and isinstance(test.left, ast.Name) and test.left.id == "__name__"
            and len(test.comparators) == 1 and isinstance(test.comparators[0], ast.Constant)
            and test.comparators[0].value == "__main__")


def load_script(script, argv):
    """Execute `script` (module + its __main__ block) up to the training loop `for global_step in ...`, with
    sys.argv = [script, *argv]. Returns (namespace, code of the loop and what follows). The namespace holds
    the script's own objects (args, env, actor, qf, optimizers, b_ser, b_hier, update, to_torch, ...), and
    since the __main__ block is module-level code they are globals: the loop looks `update` etc. up by name."""
    path = os.path.join(ROOT, script)
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    guards = [n for n in tree.body if isinstance(n, ast.If) and _is_main_guard(n.test)]
    if len(guards) != 1:
        raise RuntimeError(f"{script}: expected one `if __name__ == '__main__':` block, found {len(guards)}")
    main = guards[0]
    loops = [i for i, n in enumerate(main.body)
             if isinstance(n, ast.For) and isinstance(n.target, ast.Name) and n.target.id == "global_step"]
    if not loops:
        raise RuntimeError(f"{script}: no `for global_step in ...` training loop in the __main__ block")
    k = loops[0]
    head = ast.Module(body=[n for n in tree.body if n is not main] + main.body[:k], type_ignores=[])
    rest = ast.Module(body=main.body[k:], type_ignores=[])
    name = "_throughput_" + os.path.splitext(script)[0]
    mod = types.ModuleType(name)
    mod.__file__ = path
    sys.modules[name] = mod  # dataclasses / tyro resolve the Args class through its module
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    sys.argv = [path, *argv]
    exec(compile(head, path, "exec"), mod.__dict__)
    return mod.__dict__, compile(rest, path, "exec")


def script_argv(total, tmp, threads, extra=()):
    return [*PAPER_FLAGS, "--total-timesteps", str(total), "--learning-starts", str(LEARNING_STARTS),
            "--eval-freq", str(total + 1), "--log-freq", str(LOG_FREQ), "--checkpoint-freq", "0",
            "--runs-dir", tmp, "--threads", str(threads), *extra]


# ------------------------------------------------------------------------------------ FLOPs of one update
def update_matmuls(agent, batch, obs_dim, act_dim, hidden):
    """The matmuls one update of `agent` executes, as (weight, pass, kind, b, m_rows, fan_in, fan_out, expanded).

    kinds: linear_fwd = addmm x @ W^T (nn.Linear); linear_bwd_in = g @ W; linear_bwd_w = x^T @ g;
           bmm_fwd = baddbmm h @ w (the batched critics); bmm_bwd_in = g @ w^T; bmm_bwd_w = h^T @ g.
    FLOPs of every op: 2 * b * batch * fan_in * fan_out. A backward with weight grads costs 2x the forward
    (bwd_w + bwd_in), except a network's first layer, whose input is data (bwd_w only, 1x); a backward with
    input grads only (actor loss through the detached critic) costs 1x, its first layer included (the
    gradient flows into the action columns of cat(obs, act), and torch computes the whole input grad).
    Passes:  SAC : target  = actor fwd(next_obs) + 2 target critics fwd;  critic = 2 critics fwd + bwd (weights);
                   actor   = actor fwd + 2 critics fwd + bwd (input only) + actor bwd (weights).
             TD3 : target  = target actor fwd + 2 target critics fwd; critic as SAC; actor pass (Q_1 loss, but the
                   batched critic runs both members forward and backward) every 2nd update: weight 0.5.
             DDPG: as TD3 with one critic and the actor pass every update.
    Not counted: elementwise ops, reductions (bias grads), Adam, polyak (memory-bound, no GEMM)."""
    trunk = [(obs_dim, hidden), (hidden, hidden), (hidden, hidden)]
    heads = [(hidden, act_dim)] * (2 if agent == "sac" else 1)  # SAC: mean and log_std heads
    critic = [(obs_dim + act_dim, hidden), (hidden, hidden), (hidden, hidden), (hidden, 1)]
    nc = 1 if agent == "ddpg" else 2
    actor_w = 0.5 if agent == "td3" else 1.0

    def actor_fwd(w, p):
        return [(w, p, "linear_fwd", 1, batch, i, o, False) for i, o in trunk + heads]

    def actor_bwd(w, p):
        ops = []
        for j, (i, o) in enumerate(trunk + heads):
            ops.append((w, p, "linear_bwd_w", 1, batch, i, o, False))
            if j > 0:
                ops.append((w, p, "linear_bwd_in", 1, batch, i, o, False))
        return ops

    def critic_fwd(w, p):
        return [(w, p, "bmm_fwd", nc, batch, i, o, j == 0) for j, (i, o) in enumerate(critic)]

    def critic_bwd(w, p, weights):
        ops = []
        for j, (i, o) in enumerate(critic):
            if weights:
                ops.append((w, p, "bmm_bwd_w", nc, batch, i, o, j == 0))
            if j > 0 or not weights:
                ops.append((w, p, "bmm_bwd_in", nc, batch, i, o, False))
        return ops

    return (actor_fwd(1.0, "target: actor fwd") + critic_fwd(1.0, "target: critics fwd")
            + critic_fwd(1.0, "critic: fwd") + critic_bwd(1.0, "critic: bwd (weights)", True)
            + actor_fwd(actor_w, "actor: actor fwd") + critic_fwd(actor_w, "actor: critics fwd")
            + critic_bwd(actor_w, "actor: critics bwd (input only)", False)
            + actor_bwd(actor_w, "actor: actor bwd (weights)"))


def op_flops(op):
    _, _, _, b, m, i, o, _ = op
    return 2.0 * b * m * i * o


# ============================================================================================== child tasks
def child_env_only(cfg):
    import gymnasium as gym
    import numpy as np
    import panda_gym  # noqa: F401

    sys.path.insert(0, ROOT)
    import curriculum

    res = {}
    for label in ("plain", "ise_wrapped"):
        env = gym.make(ENV_ID)
        if label == "ise_wrapped":
            env = curriculum.E2HISEWrapper(env)
            env.set_c(0.5)  # a scaled mu_0: the wrapper's patched reset path
        env.action_space.seed(0)
        env.reset(seed=0)
        for _ in range(50):  # warm-up
            env.step(env.action_space.sample())
        rates = []
        rng = np.random.default_rng(0)
        for _ in range(cfg["blocks"]):
            n, t0 = cfg["steps"] // cfg["blocks"], time.perf_counter()
            for _ in range(n):
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                if term or trunc:
                    env.reset(seed=int(rng.integers(2**31)))
            rates.append(n / (time.perf_counter() - t0))
        env.close()
        res[label] = {"steps_per_s": median(rates), "blocks": rates}
    return res


def child_updates(cfg):
    """Real update() closures of the three scripts; matmul floor; torch profiler of SAC."""
    import numpy as np
    import torch

    threads, tmp = cfg["threads"], cfg["tmp"]
    agents = {}
    for agent, script in SCRIPTS.items():
        # The script runs its own loop for LEARNING_STARTS random steps: fills B_ser (+HER) and B_hier, no update.
        ns, rest = load_script(script, script_argv(LEARNING_STARTS, os.path.join(tmp, agent), threads))
        exec(rest, ns)
        agents[agent] = ns
    sac = agents["sac"]
    assert torch.get_num_threads() == threads, (torch.get_num_threads(), threads)
    bufs = sac["buffers"]

    def batches(ns, n):
        args = ns["args"]
        return [ns["to_torch"](bufs.sample_mixed(ns["b_ser"], ns["b_hier"], args.batch_size, ns["rng"], 0.4)[0])
                for _ in range(n)]

    def run_block(ns, n):
        """n updates, as the loop calls them (n_updates counts, TD3's policy delay alternates); mean ms."""
        data, upd, stats = batches(ns, n), ns["update"], ns["stats"]
        t0 = time.perf_counter()
        for d in data:
            td, losses = upd(d)
            stats["n_updates"] += 1
        return (time.perf_counter() - t0) * 1e3 / n

    def sample_block(ns, n):
        args = ns["args"]
        t0 = time.perf_counter()
        for _ in range(n):
            ns["to_torch"](bufs.sample_mixed(ns["b_ser"], ns["b_hier"], args.batch_size, ns["rng"], 0.4)[0])
        return (time.perf_counter() - t0) * 1e3 / n

    # ---- compute floor: every matmul of the update timed alone at its shape, same process and threads
    def make_op(kind, b, m, i, o, expanded):
        g = torch.Generator().manual_seed(0)
        rnd = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
        if kind.startswith("linear"):
            x, W, bias, gr = rnd(m, i), rnd(o, i), rnd(o), rnd(m, o)
            return {"linear_fwd": lambda: torch.addmm(bias, x, W.t()),  # F.linear
                    "linear_bwd_in": lambda: torch.mm(gr, W),
                    "linear_bwd_w": lambda: torch.mm(x.t(), gr)}[kind]
        h = rnd(m, i).unsqueeze(0).expand(b, -1, -1) if expanded else rnd(b, m, i)  # as SoftQNetwork's input
        w, bias, gr = rnd(b, i, o), rnd(b, 1, o), rnd(b, m, o)
        return {"bmm_fwd": lambda: torch.baddbmm(bias, h, w),
                "bmm_bwd_in": lambda: torch.bmm(gr, w.transpose(1, 2)),
                "bmm_bwd_w": lambda: torch.bmm(h.transpose(1, 2), gr)}[kind]

    def time_op(fn, reps=3):
        for _ in range(3):
            fn()
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < 0.004:
            fn()
            n += 1
        inner = max(1, n // 2)  # blocks of ~2 ms
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(inner):
                fn()
            ts.append((time.perf_counter() - t0) / inner)
        return median(ts)

    op_lists = {a: update_matmuls(a, ns["args"].batch_size, ns["obs_dim"], ns["act_dim"], ns["args"].hidden_dim)
                for a, ns in agents.items()}
    keys = sorted({op[2:] for ops in op_lists.values() for op in ops})
    op_fns = {k: make_op(*k) for k in keys}
    sq_fn = make_op("linear_fwd", 1, 256, 256, 256, False)

    def floor_round():
        """One measurement of every distinct matmul; returns ({agent: floor ms}, {key: s}, GFLOP/s of 256^3)."""
        t = {k: time_op(f) for k, f in op_fns.items()}
        fl = {a: sum(op[0] * t[op[2:]] for op in ops) * 1e3 for a, ops in op_lists.items()}
        return fl, t, 2.0 * 256**3 / time_op(sq_fn) / 1e9

    block = 10  # even: TD3's actor pass runs in exactly half of every block
    for ns in agents.values():
        for _ in range(3):
            run_block(ns, block)  # warm-up: Adam state, allocator
    order = list(agents)
    per_block = {a: [] for a in agents}
    floor_rounds, ratio_rounds, key_rounds, sq_rounds = {a: [] for a in agents}, {a: [] for a in agents}, [], []
    for r in range(cfg["rounds"]):  # each round: the floor, then one block per agent, rotated order
        fl, kt, sq = floor_round()
        key_rounds.append(kt)
        sq_rounds.append(sq)
        for a in order[r % 3:] + order[: r % 3]:
            ms = run_block(agents[a], block)
            per_block[a].append(ms)
            floor_rounds[a].append(fl[a])
            ratio_rounds[a].append(ms / fl[a])
    sampling = {a: median([sample_block(agents[a], block) for _ in range(5)]) for a in agents}

    res = {"threads": threads, "block": block, "rounds": cfg["rounds"],
           "b_ser_rows": len(sac["b_ser"]), "b_hier_rows": len(sac["b_hier"]),
           "gflops_256_cube": median(sq_rounds), "gflops_256_cube_max": max(sq_rounds), "agents": {},
           "matmul_shapes": [{"kind": k[0], "b": k[1], "m": k[2], "in": k[3], "out": k[4], "expanded": k[5],
                              "us_median": 1e6 * median([kt[k] for kt in key_rounds]),
                              "gflops_median": 2.0 * k[1] * k[2] * k[3] * k[4] / median([kt[k] for kt in key_rounds]) / 1e9}
                             for k in keys]}
    for a, ops in op_lists.items():
        ms, fl = median(per_block[a]), median(floor_rounds[a])
        by_pass = {}
        for op in ops:
            by_pass[op[1]] = by_pass.get(op[1], 0.0) + op[0] * 1e3 * median([kt[op[2:]] for kt in key_rounds])
        gflop = sum(op[0] * op_flops(op) for op in ops) / 1e9
        res["agents"][a] = {
            "update_ms": ms, "update_ms_min": min(per_block[a]), "update_ms_blocks": per_block[a],
            "sample_to_torch_ms": sampling[a], "floor_ms": fl, "floor_ms_min": min(floor_rounds[a]),
            "ratio_to_floor": median(ratio_rounds[a]), "ratio_of_minima": min(per_block[a]) / min(floor_rounds[a]),
            "gflop_per_update": gflop, "n_matmuls": sum(op[0] for op in ops), "floor_ms_by_pass": by_pass,
            "achieved_gflops": gflop / (ms / 1e3)}

    # ---- thread sweep for SAC: `threads` vs the other of (1, all cores), alternated, each with its own floor
    cores = len(os.sched_getaffinity(0))
    other = cores if threads != cores else 1
    if other != threads:
        sweep = {t: {"update": [], "floor": []} for t in sorted((threads, other))}
        for _ in range(cfg["sweep_rounds"]):
            for t in sweep:
                torch.set_num_threads(t)
                sweep[t]["floor"].append(floor_round()[0]["sac"])
                sweep[t]["update"].append(run_block(sac, block))
        torch.set_num_threads(threads)
        res["sac_threads_sweep"] = {str(t): {"update_ms": median(v["update"]), "update_ms_min": min(v["update"]),
                                             "floor_ms": median(v["floor"]), "floor_ms_min": min(v["floor"])}
                                    for t, v in sweep.items()}
    # ---- torch profiler: 50 SAC updates. Times from a plain profile: record_shapes / with_flops hold every op's
    # inputs and slowed the update ~4x here (their op times are not representative), so a second, shape-recording
    # profile only counts the FLOPs and lists the shapes.
    from torch.profiler import ProfilerActivity, profile

    n = cfg["profile_updates"]

    def profiled(**kw):
        data = batches(sac, n)
        t0 = time.perf_counter()
        with profile(activities=[ProfilerActivity.CPU], **kw) as prof:
            for d in data:
                sac["update"](d)
                sac["stats"]["n_updates"] += 1
        return prof, (time.perf_counter() - t0) * 1e3 / n

    prof, wall_ms = profiled()
    prof_shapes, wall_shapes_ms = profiled(record_shapes=True, with_flops=True)
    ka = prof.key_averages()
    total_self = sum(e.self_cpu_time_total for e in ka)
    mm_names = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
    mm_self = sum(e.self_cpu_time_total for e in ka if e.key in mm_names)
    prof_flops = sum(e.flops for e in prof_shapes.key_averages() if e.flops)
    u = res["agents"]["sac"]
    lines = [f"torch.profiler (CPU) of {n} SAC updates: the real update() closure of {SCRIPTS['sac']} "
             f"({' '.join(PAPER_FLAGS)}), torch {torch.__version__}, {threads} thread(s), batch 256, 3x256.",
             f"Unprofiled: {u['update_ms']:.2f} ms per update (compute floor {u['floor_ms']:.2f} ms). Profiled: "
             f"{wall_ms:.2f} ms per update; op times below are totals over the {n} updates.",
             f"Matmul ops (mm/addmm/bmm/baddbmm) self time: {mm_self / 1e3 / n:.2f} ms of {total_self / 1e3 / n:.2f} "
             f"ms per update ({100 * mm_self / max(total_self, 1):.0f} %); the rest is elementwise ops, autograd, "
             f"Adam, polyak and dispatch.",
             f"Profiler-counted matmul FLOPs per update: {prof_flops / n / 1e9:.3f} GFLOP "
             f"(analytic count, update_matmuls(): {u['gflop_per_update']:.3f} GFLOP).", "",
             "== top ops by self CPU time ==",
             ka.table(sort_by="self_cpu_time_total", row_limit=30, max_name_column_width=48), "",
             f"== ops by input shape (from the shape-recording profile, {wall_shapes_ms:.1f} ms per update: "
             "its times are inflated, use it for the shapes and call counts) ==",
             prof_shapes.key_averages(group_by_input_shape=True).table(
                 sort_by="self_cpu_time_total", row_limit=25, max_name_column_width=26)]
    res["profile_text"] = "\n".join(lines)
    res["profile_matmul_share"] = mm_self / max(total_self, 1)
    res["profile_gflop_per_update"] = prof_flops / n / 1e9
    res["profile_ms_per_update"] = wall_ms
    res["profile_top_ops_ms_per_update"] = {e.key: e.self_cpu_time_total / 1e3 / n for e in
                                            sorted(ka, key=lambda e: -e.self_cpu_time_total)[:12]}
    return res


def child_per(cfg):
    import numpy as np

    sys.path.insert(0, ROOT)
    import buffers

    N, obs_dim, act_dim, batch = 1_000_000, 18 + 3, 3, 256
    rng = np.random.default_rng(0)
    per = buffers.PrioritizedReplayBuffer(N, obs_dim, act_dim)
    chunk = 250  # one episode's 50 real + 200 HER rows
    o = rng.standard_normal((chunk, obs_dim), dtype=np.float32)
    a = rng.uniform(-1, 1, (chunk, act_dim)).astype(np.float32)
    r = -np.ones(chunk, np.float32)
    t0 = time.perf_counter()
    for _ in range(N // chunk):
        per.add(o, a, r, o, np.zeros(chunk, np.float32))
    fill_s = time.perf_counter() - t0
    for s in range(0, N, 100_000):  # realistic, spread priorities
        per.update_priorities(np.arange(s, s + 100_000), rng.exponential(1.0, 100_000))
    sample_ms, update_ms, total_ms, uniform_ms = [], [], [], []
    for i in range(cfg["iters"] + 20):
        t0 = time.perf_counter()
        b = per.sample(batch, rng, 0.4)
        t1 = time.perf_counter()
        per.update_priorities(b.idx, rng.exponential(1.0, batch))
        t2 = time.perf_counter()
        buffers.ReplayBuffer.sample(per, batch, rng)  # uniform sample of the same 1e6 rows, for reference
        t3 = time.perf_counter()
        if i >= 20:
            sample_ms.append((t1 - t0) * 1e3)
            update_ms.append((t2 - t1) * 1e3)
            total_ms.append((t2 - t0) * 1e3)
            uniform_ms.append((t3 - t2) * 1e3)
    return {"N": N, "batch": batch, "fill_s": fill_s, "iters": cfg["iters"],
            "sample_update_ms_median": median(total_ms), "sample_update_ms_p90": quantile(total_ms, 0.9),
            "sample_ms_median": median(sample_ms), "update_ms_median": median(update_ms),
            "uniform_sample_ms_median": median(uniform_ms)}


def child_memory(cfg):
    """What sac_hier.py --per --hier --ise self-paced builds (envs, networks, fused Adam, B_ser PER, B_hier), with
    both buffers filled to 1e6 rows by add(), a few real updates (Adam state, autograd) and env steps."""
    import resource

    import numpy as np

    ns, _ = load_script(SCRIPTS["sac"], script_argv(10_000, cfg["tmp"], cfg["threads"], ["--per"]))
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    b_ser, b_hier, bufs = ns["b_ser"], ns["b_hier"], ns["buffers"]
    obs_dim, act_dim = ns["obs_dim"], ns["act_dim"]
    rng = np.random.default_rng(0)
    o = rng.standard_normal((250, obs_dim), dtype=np.float32)
    a = rng.uniform(-1, 1, (250, act_dim)).astype(np.float32)
    r, t = -np.ones(250, np.float32), np.zeros(250, np.float32)
    for _ in range(b_ser.capacity // 250):  # one episode: 50 real + 200 HER rows
        b_ser.add(o, a, r, o, t)
    for _ in range(b_hier.capacity // 50):  # one stored episode: its 50 real rows
        b_hier.add(o[:50], a[:50], r[:50], o[:50], t[:50])
    for _ in range(20):  # real updates with PER sampling and priority updates
        batch, n_ser = bufs.sample_mixed(b_ser, b_hier, ns["args"].batch_size, ns["rng"], 0.4)
        td, _ = ns["update"](ns["to_torch"](batch))
        b_ser.update_priorities(batch.idx[:n_ser], td.numpy()[:n_ser])
    env, actor, torch = ns["env"], ns["actor"], ns["torch"]
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, _, term, trunc, _ = env.step(actor.act(torch.as_tensor(ns["flat"](obs))))
        if term or trunc:
            obs, _ = env.reset()
    nbytes = sum(getattr(b, f).nbytes for b in (b_ser, b_hier) for f in bufs.FIELDS) + b_ser.tree.tree.nbytes
    return {"rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, "rss_before_fill_gib": rss0,
            "buffer_arrays_gib": nbytes / 2**30, "b_ser_rows": len(b_ser), "b_hier_rows": len(b_hier)}


def _instrument(ns, acc, state):
    """Wrap the calls the loop makes, by name, with perf_counter accumulators that start at the first policy
    action (the first step after learning starts)."""
    from time import perf_counter

    def timed(name, fn, starts=False):
        acc.setdefault(name, [0.0, 0])

        def wrapper(*a, **k):
            if starts and not state["on"]:
                state["on"], state["t0"] = True, perf_counter()
                if state.get("prof") is not None:
                    state["prof"].enable()
            if not state["on"]:
                return fn(*a, **k)
            t = perf_counter()
            try:
                return fn(*a, **k)
            finally:
                state["t_last"] = e = perf_counter()
                acc[name][0] += e - t
                acc[name][1] += 1
        return wrapper

    env, ep, bufs = ns["env"], ns["episode"], ns["buffers"]
    ns["actor"].act = timed("actor.act", ns["actor"].act, starts=True)
    ns["flat"] = timed("flat", ns["flat"])
    env.step = timed("env.step", env.step)
    env.reset = timed("env.reset", env.reset)
    ep.add = timed("Episode.add", ep.add)
    ep.transitions = timed("Episode.transitions", ep.transitions)
    ep.her_transitions = timed("Episode.her_transitions", ep.her_transitions)
    ns["b_ser"].add = timed("b_ser.add", ns["b_ser"].add)
    if ns["b_hier"] is not None:
        ns["b_hier"].store_episode = timed("b_hier.store_episode", ns["b_hier"].store_episode)
    ns["ise"].update = timed("ise.update", ns["ise"].update)
    ns["writer"].add_scalar = timed("writer.add_scalar", ns["writer"].add_scalar)
    bufs.sample_mixed = timed("sample_mixed", bufs.sample_mixed)
    ns["to_torch"] = timed("to_torch", ns["to_torch"])
    ns["update"] = timed("update", ns["update"])


GROUPS = {"env (step + reset)": ("env.step", "env.reset"),
          "actor forward (flat + act)": ("flat", "actor.act"),
          "bookkeeping (Episode, HER, buffers add, HiER, ISE, logging)":
              ("Episode.add", "Episode.transitions", "Episode.her_transitions", "b_ser.add", "b_hier.store_episode",
               "ise.update", "writer.add_scalar"),
          "updates: sample_mixed": ("sample_mixed",),
          "updates: to_torch": ("to_torch",),
          "updates: update()": ("update",)}


def child_loop(cfg):
    """The real sac_hier.py loop (harness-loaded), instrumented per call, optionally under cProfile."""
    import cProfile
    import io
    import pstats

    steps, threads = cfg["steps"], cfg["threads"]
    ns, rest = load_script(SCRIPTS["sac"], script_argv(LEARNING_STARTS + steps, cfg["tmp"], threads))
    acc, state = {}, {"on": False, "prof": cProfile.Profile() if cfg["cprofile"] else None}
    _instrument(ns, acc, state)
    exec(rest, ns)
    if state["prof"] is not None:
        state["prof"].disable()
    total = state["t_last"] - state["t0"]
    res = {"steps": steps, "threads": threads, "total_s": total, "steps_per_s": steps / total,
           "calls": {k: {"total_s": v[0], "count": v[1], "ms_per_call": 1e3 * v[0] / max(v[1], 1)}
                     for k, v in acc.items()}}
    split = {g: 1e3 * sum(acc[n][0] for n in names if n in acc) / steps for g, names in GROUPS.items()}
    split["other (loop body, as_tensor, isfinite checks, ...)"] = 1e3 * total / steps - sum(split.values())
    res["ms_per_step"] = split
    res["update_ms_in_loop"] = res["calls"]["update"]["ms_per_call"]
    if state["prof"] is not None:
        s = io.StringIO()
        st = pstats.Stats(state["prof"], stream=s).strip_dirs()
        st.sort_stats("tottime").print_stats(40)
        st.sort_stats("cumulative").print_stats(40)
        res["cprofile_text"] = s.getvalue()
    return res


def child_sb3(cfg):
    import gymnasium as gym
    import panda_gym  # noqa: F401
    import stable_baselines3
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(cfg["threads"])
    total = LEARNING_STARTS + cfg["steps"]

    class Clock(BaseCallback):
        def _on_step(self):
            if self.num_timesteps == LEARNING_STARTS:  # end of the last random step; no train has run yet
                self.t0 = time.perf_counter()
            return True

        def _on_training_end(self):  # after the last train() (SB3 trains after each 50-step rollout)
            self.t1 = time.perf_counter()

    env = gym.make(ENV_ID)
    model = SAC("MultiInputPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=LEARNING_STARTS,
                batch_size=256, tau=0.005, gamma=0.95, train_freq=50, gradient_steps=50, ent_coef=0.1,
                replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="final"),
                policy_kwargs=dict(net_arch=dict(pi=[256, 256, 256], qf=[256, 256, 256])),
                seed=1, device="cpu", verbose=0)
    clock = Clock()
    model.learn(total_timesteps=total, callback=clock)
    return {"steps": cfg["steps"], "steps_per_s": cfg["steps"] / (clock.t1 - clock.t0),
            "sb3_version": stable_baselines3.__version__, "threads": torch.get_num_threads()}


CHILDREN = {"env": child_env_only, "updates": child_updates, "per": child_per, "memory": child_memory,
            "loop": child_loop, "sb3": child_sb3}


def child_main(task, cfg):
    res = CHILDREN[task](cfg)
    with open(cfg["out"], "w") as f:
        json.dump(res, f)


# ===================================================================================================== parent
SPS_LINE = re.compile(r"global_step=(\d+) SPS=(\d+)")


def run_script(agent, steps, threads, timeout):
    """One plain run of the real script; steps/s over its progress windows after learning starts."""
    with tempfile.TemporaryDirectory(prefix=f"throughput_{agent}_") as tmp:
        cmd = [sys.executable, os.path.join(ROOT, SCRIPTS[agent]), *script_argv(LEARNING_STARTS + steps, tmp, threads)]
        log = os.path.join(tmp, "log.txt")
        rc, ru, wall = spawn(cmd, log, timeout, threads)
        with open(log) as f:
            text = f.read()
    windows = [(int(s), int(v)) for s, v in SPS_LINE.findall(text) if int(s) - LOG_FREQ >= LEARNING_STARTS]
    if rc != 0 or not windows or min(v for _, v in windows) <= 0:
        print(f"  [{agent}] FAILED (exit {rc}):\n{text[-2000:]}", flush=True)
        return {"error": f"exit {rc}", "log_tail": text[-2000:]}
    secs = sum(LOG_FREQ / v for _, v in windows)
    return {"steps_per_s": len(windows) * LOG_FREQ / secs, "window_sps": [v for _, v in windows],
            "maxrss_gib": ru.ru_maxrss / 2**20, "wall_s": wall, "command": " ".join(cmd[1:])}


def fmt(x, nd=1):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def table(R):
    """Markdown table: metric, value, target, met?"""
    rows = []
    ok = lambda c: "n/a" if c is None else ("yes" if c else "no")  # noqa: E731
    env = R.get("env", {})
    rows.append(("env-only steps/s, random actions (plain / ISE-wrapped)",
                 f"{fmt(get(env, 'plain', 'steps_per_s'), 0)} / {fmt(get(env, 'ise_wrapped', 'steps_per_s'), 0)}",
                 "-", "-"))
    U = get(R, "updates", "agents") or {}
    for a in SCRIPTS:
        u = U.get(a)
        if not u:
            continue
        target = f"<= {TARGETS['update_vs_floor']:.0f}x floor" if a == "sac" else "-"
        met = ok(u["ratio_to_floor"] <= TARGETS["update_vs_floor"]) if a == "sac" else "-"
        rows.append((f"{a.upper()} update ms (floor ms, ratio)",
                     f"{fmt(u['update_ms'], 2)} ({fmt(u['floor_ms'], 2)}, {fmt(u['ratio_to_floor'], 2)}x)", target, met))
    sw = get(R, "updates", "sac_threads_sweep")
    if sw:
        ts = sorted(sw, key=int)
        rows.append((f"SAC update ms at {' / '.join(ts)} threads, alternated (floor ms)",
                     " / ".join(f"{fmt(sw[t]['update_ms'], 2)} ({fmt(sw[t]['floor_ms'], 2)})" for t in ts), "-", "-"))
    L = R.get("loop", {})
    for a in SCRIPTS:
        m = get(L, a, "median")
        if m is not None:
            rows.append((f"{a}_hier.py whole loop steps/s (median of {len(L[a]['runs'])})", fmt(m), "-", "-"))
    m = get(L, "sb3_sac", "median")
    if m is not None:
        rows.append((f"SB3 SAC + HerReplayBuffer steps/s (median of {len(L['sb3_sac']['runs'])})", fmt(m), "-", "-"))
    ratio = get(L, "ratio_sac_vs_sb3")
    rows.append(("ours / SB3 (SAC vs SAC, medians; paired median)",
                 f"{fmt(ratio, 2)}x; {fmt(get(L, 'ratio_sac_vs_sb3_paired'), 2)}x",
                 f">= {TARGETS['sac_vs_sb3']:.0f}x", ok(None if ratio is None else ratio >= TARGETS["sac_vs_sb3"])))
    p = R.get("per", {})
    pm = p.get("sample_update_ms_median")
    rows.append(("PER sample+update, batch 256 at N=1e6, ms (median / p90)",
                 f"{fmt(pm, 3)} / {fmt(p.get('sample_update_ms_p90'), 3)}", f"< {TARGETS['per_ms']:.0f} ms",
                 ok(None if pm is None else pm < TARGETS["per_ms"])))
    mem = R.get("memory", {}).get("rss_gib")
    rows.append(("peak RSS, full 1e6 B_ser (PER) + 1e6 B_hier + nets + env, GiB", fmt(mem, 2),
                 f"< {TARGETS['rss_gib']:.0f} GiB", ok(None if mem is None else mem < TARGETS["rss_gib"])))
    short = get(L, "sac", "runs")
    if short:
        rows.append(("peak RSS, plain short sac_hier.py run, GiB",
                     fmt(median([r["maxrss_gib"] for r in short if "maxrss_gib" in r]), 2), "-", "-"))
    out = ["| metric | value | target | met? |", "|---|---|---|---|"]
    out += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return "\n".join(out)


def loop_profile_text(split, prof):
    lines = [f"Whole loop of {SCRIPTS['sac']} ({' '.join(PAPER_FLAGS)}), after learning starts.", ""]
    if "ms_per_step" in split:
        lines += [f"== per-call timing of the real loop (perf_counter around each call; {split['steps']} steps after "
                  f"learning starts, {split['threads']} threads): {fmt(split['steps_per_s'])} steps/s, "
                  f"{fmt(1e3 / split['steps_per_s'], 2)} ms per env step ==", ""]
        lines += [f"  {k:<66s} {v:7.3f} ms/step" for k, v in split["ms_per_step"].items()]
        lines += ["", "  call                         count   ms/call   ms/step"]
        lines += [f"  {k:<26s} {v['count']:7d}  {v['ms_per_call']:8.3f}  {1e3 * v['total_s'] / split['steps']:8.3f}"
                  for k, v in sorted(split["calls"].items(), key=lambda kv: -kv[1]["total_s"])]
    else:
        lines.append(f"per-call timing failed: {split.get('error')}")
    lines += ["", f"== cProfile of a second run ({prof.get('steps')} steps after learning starts; cProfile inflates "
                  "Python-heavy code relative to C/BLAS time) ==", prof.get("cprofile_text", prof.get("error", ""))]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="sanity run, ~3-4 min: fewer steps, repeats, updates")
    ap.add_argument("--steps", type=int, default=None,
                    help=f"env steps after learning starts per whole-loop run (default 3000, quick 500; "
                         f"rounded up to a multiple of {LOG_FREQ})")
    ap.add_argument("--repeats", type=int, default=None, help="alternated rounds sac, sb3, td3, ddpg (default 3, quick 2)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch (and OpenMP/MKL) threads of every measured process (default 1: on a shared 2-core\n"
                         "machine 2 OpenMP threads collapse whenever another process runs; the update benchmark\n"
                         "also measures SAC at all cores, alternated with 1 thread)")
    ap.add_argument("--profile-steps", type=int, default=None, help="steps after learning starts of the loop profiles "
                                                                     "(default 2000, quick 500)")
    ap.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 runs")
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "throughput.json"))
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-cfg", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child_main(a.child, json.loads(a.child_cfg))

    q = a.quick
    steps = a.steps if a.steps is not None else (500 if q else 3000)
    steps = max(LOG_FREQ, -(-steps // LOG_FREQ) * LOG_FREQ)
    repeats = a.repeats if a.repeats is not None else (2 if q else 3)
    prof_steps = a.profile_steps if a.profile_steps is not None else (500 if q else 2000)
    T = a.threads
    out_dir = os.path.dirname(os.path.abspath(a.out))
    os.makedirs(out_dir, exist_ok=True)
    t_start = time.time()

    import numpy
    R = {"meta": {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                  "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
                  "cpu_model": cpu_model(), "cpu_flags": cpu_flags(), "cores_available": len(os.sched_getaffinity(0)),
                  "torch_threads": T, "omp_num_threads": T, "python": platform.python_version(),
                  "numpy": numpy.__version__, "env_id": ENV_ID, "config": " ".join(PAPER_FLAGS),
                  "learning_starts": LEARNING_STARTS, "steps_after_learning_starts": steps, "repeats": repeats,
                  "quick": q, "loadavg_start": os.getloadavg()}}
    try:
        from importlib.metadata import version
        R["meta"].update(torch=version("torch"), stable_baselines3=version("stable-baselines3"),
                         gymnasium=version("gymnasium"), panda_gym=version("panda-gym"))
    except Exception:  # metadata missing: versions stay unrecorded
        pass

    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"note: load average {load:.1f} at start: other processes are running, so absolute numbers are noisy "
              "(runs are alternated so that comparisons stay fair)", flush=True)

    def stage(name):
        print(f"[{time.time() - t_start:6.0f}s] {name}", flush=True)

    stage("env-only steps/s")
    R["env"] = run_child("env", {"steps": 1000 if q else 4000, "blocks": 4}, T, 300)
    stage("update ms (real update() closures), compute floor, torch profiler")
    R["updates"] = run_child("updates", {"rounds": 6 if q else 30, "sweep_rounds": 3 if q else 8, "profile_updates": 50}, T, 900)
    prof_text = R["updates"].pop("profile_text", None)
    if prof_text:
        with open(os.path.join(out_dir, "profile_sac_update.txt"), "w") as f:
            f.write(prof_text + "\n")
    stage("PER sample + update at N = 1e6")
    R["per"] = run_child("per", {"iters": 300 if q else 2000}, T, 300)
    stage("peak RSS with full buffers")
    R["memory"] = run_child("memory", {}, T, 300)

    loop = {k: {"runs": []} for k in ("sac", "sb3_sac", "td3", "ddpg")}
    timeout = 120 + steps * 0.2
    for r in range(repeats):
        for k in loop:
            if k == "sb3_sac" and a.no_sb3:
                continue
            stage(f"whole loop round {r + 1}/{repeats}: {k}, {steps} steps after learning starts")
            res = run_child("sb3", {"steps": steps}, T, timeout * 2) if k == "sb3_sac" else run_script(k, steps, T, timeout)
            loop[k]["runs"].append(res)
            if "steps_per_s" in res:
                print(f"           {res['steps_per_s']:.1f} steps/s", flush=True)
    for k, v in loop.items():
        sps = [x["steps_per_s"] for x in v["runs"] if "steps_per_s" in x]
        v["median"] = median(sps) if sps else None
    if loop["sac"]["median"] and loop["sb3_sac"]["median"]:
        loop["ratio_sac_vs_sb3"] = loop["sac"]["median"] / loop["sb3_sac"]["median"]
        pairs = [x["steps_per_s"] / y["steps_per_s"] for x, y in zip(loop["sac"]["runs"], loop["sb3_sac"]["runs"])
                 if "steps_per_s" in x and "steps_per_s" in y]
        loop["ratio_sac_vs_sb3_paired"] = median(pairs) if pairs else None
    R["loop"] = loop

    stage(f"SAC loop: per-call split ({prof_steps} steps after learning starts)")
    split = run_child("loop", {"steps": prof_steps, "cprofile": False}, T, 120 + prof_steps * 0.2)
    stage("SAC loop: cProfile")
    prof = run_child("loop", {"steps": prof_steps, "cprofile": True}, T, 120 + prof_steps * 0.4)
    with open(os.path.join(out_dir, "profile_sac_loop.txt"), "w") as f:
        f.write(loop_profile_text(split, prof) + "\n")
    prof.pop("cprofile_text", None)
    R["loop_split"] = split
    R["loop_cprofile"] = {k: v for k, v in prof.items() if k in ("steps_per_s", "ms_per_step", "error")}

    R["meta"]["loadavg_end"] = os.getloadavg()
    R["meta"]["wall_s"] = time.time() - t_start
    R["table"] = table(R)
    with open(a.out, "w") as f:
        json.dump(R, f, indent=2)
    print()
    print(R["table"])
    if "ms_per_step" in split:
        print(f"\nSAC loop, ms per env step after learning starts ({fmt(split['steps_per_s'])} steps/s instrumented):")
        for k, v in split["ms_per_step"].items():
            print(f"  {k:<66s} {v:7.3f}")
    print(f"\nwrote {a.out} and the profiles in {out_dir} ({time.time() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
