"""The figures of docs/method.md, drawn from one run's TensorBoard scalars: HiER's lambda, |B_hier| and the share of
episodes admitted; the prioritized xi; E2H-ISE's c with the training success it follows.

    python sac_hier.py --env-id PandaPush-v3 --hier --per --ise self-paced --total-timesteps 30000 \\
        --eval-freq 5000 --eval-episodes 20 --threads 1 --run-name method-figures
    python docs/method_figures.py runs/method-figures --out docs/figures
"""

import argparse
import json
import os

import pandas as pd
from matplotlib import pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

plt.switch_backend("Agg")


def read_scalars(run_dir):
    """Every scalar of the run's event files as {tag: Series of values indexed by global step}."""
    events = EventAccumulator(run_dir, size_guidance={"scalars": 0})  # 0: keep every point
    events.Reload()
    scalars = {}
    for tag in events.Tags()["scalars"]:
        points = events.Scalars(tag)
        scalars[tag] = pd.Series([p.value for p in points], index=[p.step for p in points], name=tag)
    return scalars


def need(scalars, *tags):
    missing = [t for t in tags if t not in scalars]
    if missing:
        raise SystemExit(f"error: the run logs no {', '.join(missing)}: run it with --hier --per --ise self-paced")
    return [scalars[t] for t in tags]


def hier_figure(scalars, path):
    """lambda against the returns of the training episodes, |B_hier|, and the share of episodes admitted."""
    lam, size, share, ret = need(scalars, "hier/lambda", "hier/buffer_size", "hier/admitted_share",
                                 "charts/episodic_return")
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].scatter(ret.index, ret.values, s=3, alpha=0.3, color="gray", label="return R of a training episode")
    axes[0].plot(lam.index, lam.values, color="C3", label="lambda (Eq. 2): stored in B_hier iff R > lambda")
    axes[0].set(ylabel="return")
    axes[0].legend(fontsize="small", loc="lower right")
    axes[1].plot(size.index, size.values, color="C0")
    axes[1].set(ylabel="|B_hier| (transitions)")
    axes[2].plot(share.index, share.values, color="C2")
    axes[2].set(ylabel="share admitted", xlabel="global step", ylim=(-0.02, 1.02))
    axes[0].set_title("HiER: the highlight buffer B_hier")
    save(fig, path)


def xi_figure(scalars, args, path):
    """The prioritized xi (Eq. 4) between its clip bounds, with the fixed xi of runs without PER."""
    (xi,) = need(scalars, "hier/xi")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(xi.index, xi.values, color="C1", label="xi (Eq. 4): share of the batch from B_hier")
    for bound in ("hier_xi_min", "hier_xi_max"):
        ax.axhline(args[bound], color="gray", linestyle="--", linewidth=1)
    ax.axhline(args["hier_xi"], color="C0", linestyle=":", label=f"Z_xi = {args['hier_xi']} (fix mode, the start)")
    ax.set(xlabel="global step", ylabel="xi", ylim=(0, 1), title="HiER with PER: the prioritized xi")
    ax.legend(fontsize="small", loc="upper right")
    save(fig, path)


def ise_figure(scalars, args, path):
    """c of the self-paced E2H-ISE (Eq. 5) and the training success over the last w episodes it reacts to."""
    c, success = need(scalars, "ise/c", "charts/success_rate")
    window = success.rolling(args["ise_w"], min_periods=1).mean()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(c.index, c.values, color="C4", label="c: scale of mu_0 (0: one point, 1: the env's own)")
    ax.plot(window.index, window.values, color="C2", alpha=0.8,
            label=f"training success over the last w = {args['ise_w']} episodes")
    for psi in ("ise_psi_low", "ise_psi_high"):
        ax.axhline(args[psi], color="gray", linestyle="--", linewidth=1)
    if "eval/success_rate" in scalars:
        ev = scalars["eval/success_rate"]
        ax.plot(ev.index, ev.values, "k^", markersize=5, label="evaluation success (c = 1)")
    ax.set(xlabel="global step", ylim=(-0.02, 1.02), title="E2H-ISE, self-paced: Psi_low, Psi_high dashed")
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    save(fig, path)


def save(fig, path):
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {path}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", help="a run folder of sac_hier.py (or td3/ddpg) with TensorBoard events and args.json")
    p.add_argument("--out", default=os.path.join("docs", "figures"), help="folder of the figures")
    a = p.parse_args(argv)
    with open(os.path.join(a.run_dir, "args.json")) as f:
        args = json.load(f)
    scalars = read_scalars(a.run_dir)
    os.makedirs(a.out, exist_ok=True)
    hier_figure(scalars, os.path.join(a.out, "hier_lambda.png"))
    xi_figure(scalars, args, os.path.join(a.out, "hier_xi.png"))
    ise_figure(scalars, args, os.path.join(a.out, "ise_c.png"))


if __name__ == "__main__":
    main()
