"""How a run learns, at each of its evaluations: lambda, |B_hier|, the share of offered episodes B_hier admitted,
mean Q, mean log pi and the training success rate, read from the run's TensorBoard events into scalars.csv.

    python benchmarks/scalars.py RUN_DIR                        # a run of our scripts: writes RUN_DIR/scalars.csv
    python benchmarks/scalars.py RUN_DIR --authors LOG_DIR...   # a run of the authors' code (LOG_DIR: logs/<name>/0)

The rows are the steps of RUN_DIR/eval.csv. Ours log every --log-freq steps, after the evaluation of that step; the
authors' code logs at each evaluation, at its t = global_step - 1. The training success rate is the mean over the
last 10 training episodes that ended by the evaluation (the authors' rollout/success_rate: a window of 10). The
authors' logger has no admitted share, mean Q or mean log pi: those columns stay empty for their runs.
`benchmarks/run.py --export` writes scalars.csv beside each exported run of ours.
"""

import argparse
import glob
import os
import warnings

import pandas as pd

COLUMNS = ["lambda", "hier_buffer_size", "hier_admitted_share", "q_mean", "log_pi_mean", "train_success_rate"]
OURS = {"hier/lambda": "lambda", "hier/buffer_size": "hier_buffer_size", "hier/admitted_share": "hier_admitted_share",
        "losses/qf_values": "q_mean", "losses/log_pi": "log_pi_mean"}
AUTHORS = {"hier/lambda": "lambda", "hier/buffer_size": "hier_buffer_size",
           "rollout/success_rate": "train_success_rate"}
SUCCESS_WINDOW = 10  # training episodes in the success rate (the authors' logger.rollout.stats_window_size)


def scalar_events(path):
    """{tag: [(step, value), ...]} of every scalar under ``path``, an events file or a folder (all its events files),
    as TensorBoard reads them: where a writer restarted with a purge step (a resumed run of ours), the steps it logs
    again replace the old ones."""
    from tensorboard.backend.event_processing import event_accumulator  # only here: run.py imports this module

    acc = event_accumulator.EventAccumulator(path, size_guidance={"scalars": 0})  # 0: every point
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def events(paths):
    """{tag: {step: value}} of every scalar under ``paths``; where they overlap (a resumed run), the later wins."""
    out = {}
    for path in sorted(paths, key=os.path.getmtime):
        for tag, points in scalar_events(path).items():
            out.setdefault(tag, {}).update(points)
    return out


def table(steps, tags, names, offset=0):
    """A row per step of ``steps``: the value of each tag of ``names`` logged at step - offset."""
    rows = pd.DataFrame({"global_step": steps})
    for tag, name in names.items():
        rows[name] = [tags.get(tag, {}).get(int(step) - offset) for step in steps]
    return rows.reindex(columns=["global_step", *COLUMNS])


def ours(run_dir):
    """scalars.csv's rows for a run folder of our scripts (eval.csv and events.out.tfevents.*)."""
    steps = pd.read_csv(os.path.join(run_dir, "eval.csv")).global_step.to_numpy()
    tags = events([run_dir])  # the folder, as TensorBoard reads it: a resume's purge applied
    rows = table(steps, tags, OURS)
    success = pd.Series(tags.get("charts/success_rate", {}), dtype=float).sort_index()
    rows["train_success_rate"] = [success[success.index <= s].tail(SUCCESS_WINDOW).mean() for s in steps]
    return rows


def authors(log_dirs, run_dir):
    """scalars.csv's rows for a run of the authors' code: its TensorBoard runs under each of log_dirs/runs (a resumed
    run logs each start to a new logs/<name>/<i>), the steps of run_dir/eval.csv (global_step = their t + 1)."""
    steps = pd.read_csv(os.path.join(run_dir, "eval.csv")).global_step.to_numpy()
    files = [f for d in log_dirs for f in glob.glob(os.path.join(d, "runs", "**", "events.*"), recursive=True)]
    return table(steps, events(files), AUTHORS, offset=1)


def write(rows, run_dir):
    rows.to_csv(os.path.join(run_dir, "scalars.csv"), index=False)  # empty cells where a value is missing


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", metavar="RUN_DIR", help="the run folder: its eval.csv gives the steps")
    p.add_argument("--authors", nargs="+", metavar="LOG_DIR", help="a run of the authors' code: its logs/<name>/<i>s")
    a = p.parse_args(argv)
    if not os.path.isfile(os.path.join(a.run_dir, "eval.csv")):
        p.error(f"no eval.csv in {a.run_dir}")
    rows = authors(a.authors, a.run_dir) if a.authors else ours(a.run_dir)
    write(rows, a.run_dir)
    print(f"{len(rows)} evaluations -> {os.path.join(a.run_dir, 'scalars.csv')}")


if __name__ == "__main__":
    main()
