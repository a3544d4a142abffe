"""Do two versions of the agent scripts train the same weights? The same short checkpointed run with each (and a
crash-resume with the new one, SIGKILL after a checkpoint); the checkpoints' tensors and numbers, the saved models
and eval.csv must be equal, bit for bit. For a change that must not alter training (e.g. while a grid runs the old
code), with the old version checked out elsewhere (`git worktree add --detach ../old <commit>`):

  python tests/same_weights.py ../old . [--scripts sac_hier.py td3_hier.py] [--work DIR] [-- flags]

Checkpoints are compared by content, not bytes: numpy arrays and tensors by dtype, shape and bytes, the rest by ==.
Entries only one version has (e.g. a new counter) are listed, not compared. A version that writes no checkpoint at
the end of the run (before issue 58) ends on its last periodic one: the new version's is then the crash run's
checkpoint when it was killed, the same step. Exit code 1 when anything differs.
"""
import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile

import numpy as np
import torch

FLAGS = ["--env-id", "PandaPush-v3", "--total-timesteps", "3000", "--eval-freq", "1000", "--eval-episodes", "5",
         "--checkpoint-freq", "1000", "--learning-starts", "500", "--hier", "--ise", "self-paced", "--per",
         "--save-model", "--seed", "3", "--log-freq", "500", "--hidden-dim", "64", "--batch-size", "64"]
KILL_AT = "global_step=2500"  # the crash: after the checkpoint at ~2000, before the end


def start(script_dir, script, work, name, flags, extra=()):
    cmd = [sys.executable, os.path.join(os.path.abspath(script_dir), script), *flags, *extra, "--runs-dir", work,
           "--run-name", name, "--threads", "1"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=work, env=env)


def finish(proc, what):
    out, err = proc.communicate()
    if proc.returncode != 0:
        sys.exit(f"{what} failed ({proc.returncode}):\n{err[-3000:]}")
    return out


def leaves(x, path=""):
    """{path: value} of nested dicts / lists / tuples; tensors as numpy arrays."""
    if isinstance(x, dict):
        return {k: v for key, item in x.items() for k, v in leaves(item, f"{path}/{key}").items()}
    if isinstance(x, (list, tuple)):
        return {k: v for i, item in enumerate(x) for k, v in leaves(item, f"{path}/{i}").items()}
    if isinstance(x, torch.Tensor):
        return {path: x.numpy()}
    return {path: x}


def checkpoint_leaves(path):
    """Everything a checkpoint holds but its configuration, the agent's and the components' states side by side."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)  # the old format may hold numpy arrays
    state = {k: ckpt[k] for k in ("global_step", "eval_rows", "stats", "rng")}
    state["parts"] = {**ckpt.get("agent", {}), **ckpt["parts"]}  # one dict "parts" before, "agent" + "parts" now
    return leaves(state)


def same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return type(a) is type(b) and a == b


def compare(dir_a, dir_b, label, earlier=None):
    """Lines describing what differs between two run folders ([] when nothing does); `earlier`: another checkpoint
    of dir_b's run, compared instead where dir_a's last checkpoint is at its step."""
    bad = []
    a, b = (checkpoint_leaves(os.path.join(d, "checkpoint.pt")) for d in (dir_a, dir_b))
    if earlier and a["/global_step"] != b["/global_step"]:
        b = checkpoint_leaves(earlier)
        print(f"{label}: the old version's last checkpoint is at step {a['/global_step']}, the new one's at the end:"
              f" compared with {earlier}")
    bad += [f"{label}: checkpoint{k} differs" for k in sorted(a.keys() & b.keys()) if not same(a[k], b[k])]
    only = sorted(a.keys() ^ b.keys())
    print(f"{label}: checkpoint step {a['/global_step']} vs {b['/global_step']}, {len(a.keys() & b.keys())} entries "
          f"compared" + (f"; only in one: {', '.join(only)}" if only else ""))
    models = [torch.load(os.path.join(d, f), weights_only=True) for d in (dir_a, dir_b)
              for f in os.listdir(d) if f.endswith(".cleanrl_model")]
    ma, mb = leaves(models[0]), leaves(models[1])
    bad += [f"{label}: saved model{k} differs" for k in ma if k not in mb or not same(ma[k], mb[k])]
    if open(os.path.join(dir_a, "eval.csv")).read() != open(os.path.join(dir_b, "eval.csv")).read():
        bad.append(f"{label}: eval.csv differs")
    return bad


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("old", help="the folder of the old scripts (and their buffers.py, curriculum.py)")
    p.add_argument("new", help="the folder of the new scripts")
    p.add_argument("--scripts", nargs="+", default=["sac_hier.py", "td3_hier.py", "ddpg_hier.py"])
    p.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "same_weights"), help="runs (emptied first)")
    args = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    flags = FLAGS + extra
    bad = []
    for script in args.scripts:
        work = os.path.join(args.work, script[:-3])
        shutil.rmtree(work, ignore_errors=True)
        os.makedirs(work)
        runs = {name: start(d, script, work, name, flags) for name, d in (("old", args.old), ("new", args.new))}
        crash = start(args.new, script, work, "crash", flags)
        for line in crash.stdout:
            if line.startswith(KILL_AT):
                break
        crash.send_signal(signal.SIGKILL)
        crash.communicate()
        ckpt = os.path.join(work, "crash", "checkpoint.pt")
        killed = os.path.join(work, "checkpoint-at-the-kill.pt")
        shutil.copyfile(ckpt, killed)  # the new version's last periodic checkpoint
        resumed = start(args.new, script, work, "crash", ["--resume", ckpt])
        for name, proc in runs.items():
            finish(proc, f"{script} {name}")
        finish(resumed, f"{script} resumed")
        print(f"{script}: killed after {KILL_AT}, resumed from {ckpt}")
        bad += compare(os.path.join(work, "old"), os.path.join(work, "new"), f"{script} old vs new", killed)
        bad += compare(os.path.join(work, "new"), os.path.join(work, "crash"), f"{script} new vs new crash-resumed")
    print("\n".join(bad) if bad else "identical: checkpoints, saved models and eval.csv")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
