"""B_hier admission, PandaSlide-v3 HiER [HER] at T = 5e5 (lambda predefined -50 -> -10, z_sat 0.8): ours against
the authors', and what the difference weighs in a run of the authors' code.

    python -m benchmarks.authors_checks.hier_admission <dest>/code [<run folder> <logs/<name>>]

1. Both codes' own classes (our HighlightBuffer with its defaults; their predefinedHiER with the config.yaml that
   their run authors_PandaSlide-v3_hier_her_r1 read, under benchmarks/results/authors/) decide on every return R
   in -50..0 of an episode offered at every evaluation (ours at global_step k * 1e4, theirs at t = k * 1e4 - 1:
   their loop counts t from 0) and at every training step on a 10-step grid. Printed: where the decisions differ.
2. Given a run of the authors' code (the folder with its resume.patch checkpoint.pt, and its logs/<name> folder of
   TensorBoard runs), its B_hier split into episodes (done = 1 ends one) and the logged B_hier size after each
   evaluation, and its eval.csv: per 1e4 steps, the episodes admitted, and of them those our rule would refuse at
   most. The evaluation's episodes are the last ones admitted before its logged size, and no more of them than it
   had successes (100 x success rate): among those last ones, the episodes with R equal to that evaluation's
   integer lambda (-10 once lambda has saturated) bound the refusals from above. From 0.8 T on, ours also refuses
   the training episodes with R = -10; those are counted apart.
"""

import glob
import os
import sys

import numpy as np
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, sys.argv[1])  # the authors' code, given on the command line
from rltrain.algos.hier.predefinedHiER import predefinedHiER  # noqa: E402

import buffers  # noqa: E402

EVAL_FREQ = 10_000
config_dir = os.path.join(ROOT, "benchmarks", "results", "authors", "authors_PandaSlide-v3_hier_her_r1")
cfg = yaml.safe_load(open(os.path.join(config_dir, "config.yaml")))
cfg["environment"].update(obs_dim=1, act_dim=1)  # "auto" in the file; B_hier's rows are not read here
cfg["buffer"]["hier"]["buffer_size"] = 10
T = int(cfg["trainer"]["total_timesteps"])
theirs = predefinedHiER(cfg)
ours = buffers.HighlightBuffer(10, 1, 1, total_timesteps=T)
row = (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), np.zeros((1, 1)), np.zeros(1))


def differ(our_step, their_t):
    """The returns R in -50..0 that one code admits and the other does not, offered at that step."""
    out = []
    for R in range(-50, 1):
        theirs.replay_buffer.size = 0
        theirs.store_episode([(0, 0, R, 0, False)], True, their_t)
        if ours.store_episode(row, float(R), our_step) != (theirs.replay_buffer.size > 0):
            out.append((R, ours.lam, theirs.lambda_t))
    return out


evals = {k: differ(k * EVAL_FREQ, k * EVAL_FREQ - 1) for k in range(1, T // EVAL_FREQ + 1)}
print("evaluations where the codes decide differently:", sum(bool(v) for v in evals.values()), "of", len(evals))
for k in (1, 20, 30, 40, 41, 50):
    print(f"  eval {k}: (R, our lambda, their lambda) admitted by theirs only: {evals[k]}")
train = [(t, d) for t in range(10, T, 10) if (d := differ(t + 1, t))]
early = [(t, d) for t, d in train if t < 0.8 * T]
print(f"training steps (every 10th, t = 10..{T - 10}) where they differ: {len(train) - len(early)} of the "
      f"{int(0.2 * T) // 10} at t >= 0.8 T; {len(early)} before, all at t = multiples of 1e4: "
      f"{all(t % EVAL_FREQ == 0 for t, _ in early)}; e.g. {early[:1]}")

if len(sys.argv) > 3:
    import torch

    from benchmarks import scalars  # the one TensorBoard reader

    ckpt = torch.load(os.path.join(sys.argv[2], "checkpoint.pt"), weights_only=True, map_location="cpu")
    h = ckpt["hier_buffer"]
    rew, done = h["rew_buf"][: h["size"]].numpy(), h["done_buf"][: h["size"]].numpy()
    ends = np.flatnonzero(done > 0.5)
    R = np.add.reduceat(rew, np.r_[0, ends[:-1] + 1])
    logged = scalars.events(glob.glob(os.path.join(sys.argv[3], "*", "runs"))).get("hier/buffer_size", {})
    size = {(step + 1) // EVAL_FREQ: int(value) for step, value in logged.items()}  # a later start wins
    success = dict(np.loadtxt(os.path.join(sys.argv[2], "eval.csv"), delimiter=",", skiprows=1, usecols=(0, 1)))
    print(f"\nthe authors' run at t = {ckpt['t']}: B_hier holds {h['size']} rows, {len(ends)} episodes")
    print("k (steps (k-1)e4..ke4): episodes admitted; at most refused by ours: at the evaluation, in training")
    total = np.zeros(3, int)
    for k in [k for k in sorted(size) if size[k] <= h["size"]]:
        admitted = np.flatnonzero((ends >= size.get(k - 1, 0)) & (ends < size[k]))
        tail = admitted[len(admitted) - min(len(admitted), round(100 * success[k * EVAL_FREQ])):]
        lam_k = round(ours.update_lambda(k * EVAL_FREQ))  # an integer at every evaluation (part 1)
        at_eval = int((R[tail] == lam_k).sum())
        in_training = int((R[admitted] == lam_k).sum()) - at_eval if (k - 1) * EVAL_FREQ >= ours.lambda_z_sat * T else 0
        total += (len(admitted), at_eval, in_training)
        print(f"  {k}: {len(admitted)}; {at_eval}, {in_training}")
    print(f"in all: {total[0]} episodes admitted; at most refused by ours: {total[1]} at the evaluations, "
          f"{total[2]} in training")
