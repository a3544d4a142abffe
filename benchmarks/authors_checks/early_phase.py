"""The early phase of PandaSlide-v3 HiER [HER] (T = 5e5): evaluation success and B_hier rows at each of the first
evaluations, our runs against the authors' code, from each run's TensorBoard events.

    python -m benchmarks.authors_checks.early_phase --ours <run folder> ... --authors <logs/<name>> ...

Ours: run folders of sac_hier.py (eval.csv, and events.out.tfevents.* with hier/buffer_size logged every 1,000
steps), read at global_step k * 1e4. The authors': logs/<name> folders of their runs (TensorBoard runs under
<n>/runs/, one per start of a resumed run), read at their t = k * 1e4 - 1, where they evaluate and log (their loop
counts t from 0). B_hier rows after each evaluation: both codes offer the evaluation episodes to B_hier first.
"""

import argparse
import glob
import os
import warnings

import pandas as pd

from benchmarks import scalars  # the one TensorBoard reader

warnings.simplefilter("ignore")  # TensorBoard's notes on a missing TensorFlow


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ours", nargs="+", required=True, metavar="RUN_DIR")
    p.add_argument("--authors", nargs="+", required=True, metavar="LOG_DIR")
    p.add_argument("--evals", type=int, default=6, help="the first evaluations to show (default: %(default)s)")
    a = p.parse_args()
    rows = []
    for d in a.ours:
        success = pd.read_csv(os.path.join(d, "eval.csv")).set_index("global_step").success_rate.to_dict()
        rows_hier = scalars.events([d]).get("hier/buffer_size", {})  # the folder, as TensorBoard reads it
        for k in range(1, a.evals + 1):
            rows.append(("ours", os.path.basename(d), k * 10_000, success.get(k * 10_000), rows_hier.get(k * 10_000)))
    for d in a.authors:
        tags = scalars.events(glob.glob(os.path.join(d, "*", "runs", "events.out.tfevents.*")))  # a later start wins
        success, rows_hier = tags.get("eval/success_rate", {}), tags.get("hier/buffer_size", {})
        for k in range(1, a.evals + 1):
            t = k * 10_000 - 1
            rows.append(("authors' code", os.path.basename(d), k * 10_000, success.get(t), rows_hier.get(t)))
    df = pd.DataFrame(rows, columns=["code", "run", "step", "eval success", "B_hier rows"])
    for what in ("eval success", "B_hier rows"):
        print(f"{what} after the evaluation at each step:")
        print(df.pivot(index=["code", "run"], columns="step", values=what).to_string(), end="\n\n")


if __name__ == "__main__":
    main()
