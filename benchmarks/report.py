"""Results report for HiER / HiER+ / E2H-ISE runs (paper protocol, rliable statistics).

Usage::

    python benchmarks/report.py RESULTS_DIR [RESULTS_DIR ...] --out benchmarks/results/report \
        [--metric best|last] [--reps 2000] [--seed 0] [--readme README.md] [--pair "X vs Y" ...]

Every folder below the given directories that holds both ``eval.csv`` and ``args.json`` is one run.
Runs are grouped by (env_id, configuration label). The label is ``args["config"]`` (or the ``config`` of the
``config.json`` that benchmarks/run.py writes beside it) when present, prefixed with the algorithm for non-SAC
runs (run.py's labels carry none), otherwise it is derived from the flags with the paper's naming
("Algorithm [Components]"):

* Baseline: no HiER, no ISE;  HiER: HiER only;  ISE: E2H-ISE only;  HiER+: HiER and E2H-ISE;
* components: "[HER]", "[PER]", "[HER & PER]" or nothing;
* non-SAC algorithms are prefixed in upper case, e.g. "TD3 HiER+ [HER]".

Evaluation protocol (paper, Section V-A): the base datapoint of each run is its *best* evaluation
success rate (``--metric last`` uses the last one instead). For every (env, config) and for every
config across envs, IQM, mean, median and optimality gap (target 1.0) are reported with 95%
percentile stratified-bootstrap confidence intervals computed by rliable (no task bootstrapping,
the rliable default that the paper used). Probability of improvement is computed on the envs two
configs share; performance profiles are run-score distributions over all runs and envs.

Against the paper: ``PAPER_RESULTS`` holds the paper's per-task statistics of the best success rate
(Horváth et al., IEEE Access 2024, Tables 4, 6, 7 and 9; 10 runs, 5e5 steps), keyed by our env ids (the
paper's Fetch -v2 tasks are our -v4 ones) and our labels. For every env with runs, the report lists our IQM
[95% CI] next to the paper's, our rank vs the paper's among the configs both have (per base algorithm), one
sentence that checks every such pair's order (agrees / disagrees, "tie within CI" when our two CIs overlap),
and a caveat on our budget and seeds vs the paper's; the same is in ``summary.json["paper_comparison"]``.

Matched budget: when the runs of an env reached different steps (a grid still running, runs of different
``--total-timesteps``), the runs of that env are also scored with their evaluations up to the *matched budget*:
the largest step that at least one run of every config has reached (runs short of it, e.g. a seed that has
just started, are left out of that table and named in the notes). The per-env section shows that table under
the full one (``summary.json["matched"]``), and the comparison against the paper uses it, so configs are
ordered on equal steps rather than a finished run against a half-finished one.

Outputs (in ``--out``): ``report.md``, ``summary.json``, ``curves_<env>.png`` (learning curves),
``aggregate_intervals.png``, ``performance_profile.png`` and, when there are pairs,
``probability_of_improvement.png``. ``--readme`` replaces the text between
``<!-- results:start -->`` and ``<!-- results:end -->`` in that file with the tables.

Notes on the statistics:

* Per env, "median" is the median over runs (as in the paper's per-task tables). rliable's
  ``aggregate_median`` is the median of per-task *means*, which for a single task equals the mean;
  it is used for the across-env aggregate only.
* rliable's stratified bootstrap draws its indices from NumPy's *global* RNG (``np.random.choice``)
  whatever ``random_state`` is passed, so every rliable call here runs under ``np.random.seed``
  (the global state is restored afterwards).
* rliable needs a (runs x tasks) matrix. When a config has a different number of runs on different
  envs, the across-env statistics use the first ``min`` runs (sorted by seed) of each env; the
  number used is reported.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import math
import os
import re
import sys
import warnings
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

START_MARKER = "<!-- results:start -->"
END_MARKER = "<!-- results:end -->"

ALGORITHM_NAMES = ("Baseline", "HiER", "ISE", "HiER+")
ALGO_ORDER = {"sac": 0, "td3": 1, "ddpg": 2}
PAIR_SEPARATOR = " vs "
_POI_SEP = "\x1f"  # internal separator for rliable's probability-of-improvement plot (not in labels)


class ReportError(Exception):
    """A problem with the inputs that should end the CLI with a clear message."""


# ----------------------------------------------------------------------------- runs


@dataclasses.dataclass
class Run:
    path: str
    args: Dict[str, Any]
    env_id: str
    label: str
    algo: str
    seed: Optional[int]
    steps: np.ndarray
    success: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    finished: bool

    @property
    def n_evals(self) -> int:
        return int(self.steps.size)

    @property
    def last_step(self) -> int:
        return int(self.steps[-1])

    @property
    def best_success(self) -> float:
        return float(np.max(self.success))

    @property
    def last_success(self) -> float:
        return float(self.success[-1])

    @property
    def last_return(self) -> float:
        return float(self.returns[-1])

    def score(self, metric: str) -> float:
        if metric == "best":
            return self.best_success
        if metric == "last":
            return self.last_success
        raise ValueError(f"unknown metric {metric!r} (expected 'best' or 'last')")


def _truthy(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes", "on", "y", "t")
    return bool(value)


def ise_enabled(value: Any) -> bool:
    if value is None or value is False:
        return False
    if isinstance(value, str):
        return value.strip().lower() not in ("", "none", "false", "off", "no", "0")
    return bool(value)


def algorithm_name(args: Dict[str, Any]) -> str:
    """Paper's algorithm name from the flags: Baseline, HiER, ISE or HiER+."""
    hier = _truthy(args.get("hier", False))
    ise = ise_enabled(args.get("ise", "none"))
    return {(False, False): "Baseline", (True, False): "HiER", (False, True): "ISE", (True, True): "HiER+"}[
        (hier, ise)
    ]


def components(args: Dict[str, Any]) -> List[str]:
    return [name for name, key in (("HER", "her"), ("PER", "per")) if _truthy(args.get(key, False))]


def derive_label(args: Dict[str, Any]) -> str:
    """Paper-style label from the run flags, e.g. "HiER+ [HER & PER]" or "TD3 Baseline"."""
    label = algorithm_name(args)
    comps = components(args)
    if comps:
        label += " [" + " & ".join(comps) + "]"
    algo = str(args.get("algo", "sac") or "sac").lower()
    if algo != "sac":
        label = f"{algo.upper()} {label}"
    return label


def config_label(args: Dict[str, Any]) -> str:
    """``args["config"]`` when set (benchmarks/run.py's label), else derive_label.

    run.py's labels carry no algorithm (its table9 preset runs "HiER+" with td3_hier.py and
    ddpg_hier.py), so a non-SAC run gets its upper-case algo prefix here ("TD3 HiER+ [HER]"): otherwise its
    runs would be pooled with the SAC runs of the same label.
    """
    cfg = args.get("config")
    if isinstance(cfg, str) and cfg.strip():
        label = cfg.strip()
        algo = str(args.get("algo", "sac") or "sac").lower()
        if algo != "sac" and not label.upper().startswith(algo.upper() + " "):
            label = f"{algo.upper()} {label}"
        return label
    return derive_label(args)


def _float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_eval_csv(path: str) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of eval.csv sorted by global_step; rows that are incomplete (e.g. being written) are skipped."""
    rows = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not {"global_step", "success_rate"} <= set(reader.fieldnames):
            raise ReportError(f"{path}: expected a header with global_step,success_rate,mean_return,mean_length")
        for row in reader:
            step = _float(row.get("global_step"))
            succ = _float(row.get("success_rate"))
            if not (math.isfinite(step) and math.isfinite(succ)):
                continue
            rows.append((step, succ, _float(row.get("mean_return")), _float(row.get("mean_length"))))
    rows.sort(key=lambda r: r[0])
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    return arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]


def find_run_dirs(roots: Sequence[str], need: str = "args.json") -> List[str]:
    """Folders below ``roots`` that hold eval.csv and ``need`` (args.json: our runs; config.json: any run)."""
    found = []
    for root in roots:
        if not os.path.isdir(root):
            raise ReportError(f"results directory does not exist: {root}")
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            if "eval.csv" in filenames and need in filenames:
                found.append(os.path.normpath(dirpath))
    # the same folder may be reachable from two roots
    return sorted(set(found))


def load_run(run_dir: str) -> Optional[Run]:
    """A run from eval.csv and its args.json and/or config.json (run.py's, or an authors' code export's)."""
    args: Dict[str, Any] = {}
    if os.path.exists(os.path.join(run_dir, "args.json")):
        with open(os.path.join(run_dir, "args.json"), encoding="utf-8") as f:
            args = json.load(f)
    if not isinstance(args, dict):
        raise ReportError(f"{run_dir}/args.json is not a JSON object")
    config_path = os.path.join(run_dir, "config.json")  # written by benchmarks/run.py: the grid's label
    if os.path.exists(config_path) and "config" not in args:
        with open(config_path, encoding="utf-8") as f:
            args = {**json.load(f), **args}
    steps, success, returns, lengths = read_eval_csv(os.path.join(run_dir, "eval.csv"))
    if steps.size == 0:
        return None
    seed = args.get("seed")
    try:
        seed = int(seed) if seed is not None else None
    except (TypeError, ValueError):
        seed = None
    return Run(
        path=run_dir,
        args=args,
        env_id=str(args.get("env_id", "unknown-env")),
        label=config_label(args),
        algo=str(args.get("algo", "sac") or "sac").lower(),
        seed=seed,
        steps=steps,
        success=success,
        returns=returns,
        lengths=lengths,
        finished=os.path.isfile(os.path.join(run_dir, "summary.json")),
    )


def load_runs(roots: Sequence[str]) -> Tuple[List[Run], List[str]]:
    """All runs below ``roots`` plus notes about folders that were skipped."""
    notes = []
    runs = []
    for run_dir in find_run_dirs(roots):
        try:
            run = load_run(run_dir)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            notes.append(f"skipped `{run_dir}`: unreadable ({exc})")
            continue
        if run is None:
            notes.append(f"skipped `{run_dir}`: eval.csv has no evaluation rows yet")
            continue
        runs.append(run)
    return runs, notes


def _run_sort_key(run: Run):
    return (run.seed if run.seed is not None else math.inf, run.path)


def config_sort_key(label: str, args: Dict[str, Any]):
    """Paper table order: algo, then Baseline/HiER/ISE/HiER+, then none/HER/PER/HER & PER."""
    algo = str(args.get("algo", "sac") or "sac").lower()
    comps = tuple(components(args))
    comp_order = {(): 0, ("HER",): 1, ("PER",): 2, ("HER", "PER"): 3}.get(comps, 4)
    return (ALGO_ORDER.get(algo, 9), algo, ALGORITHM_NAMES.index(algorithm_name(args)), comp_order, label)


# ----------------------------------------------------------------------------- the paper's numbers

# Horváth et al., "HiER: Highlight Experience Replay for Boosting Off-Policy Reinforcement Learning Agents",
# IEEE Access 2024. Per-task statistics of the *best* evaluation success rate of each run, 10 runs (seeds)
# per (config, task), 5e5 environment steps per run. Each table row below is written as in the paper: six
# columns (Mean, Median, IQM, OG, Max, Std), each a tuple with one number per task of the table, in the
# table's task order. None = not readable unambiguously in the paper's text.
PAPER_STEPS = 500_000
PAPER_SEEDS = 10
PAPER_COLUMNS = ("mean", "median", "iqm", "og", "max", "std")
PAPER_CITATION = "Horváth et al., IEEE Access 2024"

_PAPER_TABLES_RAW: Dict[str, Dict[str, Any]] = {
    # Table 4 (Panda-Gym, SAC; its rows "Baseline [HER]", "HiER [HER]", "HiER+ [HER]" are Table 3).
    "Tab. 4": {
        "tasks": ("PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"),
        "rows": {
            "Baseline": ((0.16, 0.12, 0.07), (0.15, 0.05, 0.07), (0.15, 0.08, 0.07), (0.84, 0.88, 0.93), (0.21, 0.34, 0.09), (0.03, 0.13, 0.01)),
            "Baseline [HER]": ((0.97, 0.38, 0.27), (0.98, 0.37, 0.28), (0.97, 0.37, 0.27), (0.03, 0.62, 0.73), (0.99, 0.45, 0.32), (0.02, 0.04, 0.03)),
            "Baseline [PER]": ((0.26, 0.25, 0.08), (0.25, 0.27, 0.09), (0.25, 0.27, 0.08), (0.74, 0.75, 0.92), (0.43, 0.42, 0.10), (0.07, 0.14, 0.01)),
            "Baseline [HER & PER]": ((0.93, 0.37, 0.28), (0.94, 0.37, 0.28), (0.93, 0.37, 0.27), (0.07, 0.63, 0.72), (0.97, 0.43, 0.33), (0.03, 0.02, 0.02)),
            "HiER": ((0.44, 0.29, 0.09), (0.44, 0.28, 0.09), (0.44, 0.29, 0.09), (0.56, 0.71, 0.91), (0.57, 0.39, 0.11), (0.09, 0.07, 0.01)),
            "HiER [HER]": ((1.00, 0.79, 0.39), (1.00, 0.81, 0.39), (1.00, 0.81, 0.39), (0.00, 0.21, 0.61), (1.00, 0.91, 0.42), (0.00, 0.09, 0.02)),
            "HiER [PER]": ((0.80, 0.41, 0.13), (0.88, 0.42, 0.13), (0.83, 0.44, 0.13), (0.20, 0.59, 0.87), (0.98, 0.66, 0.16), (0.15, 0.17, 0.02)),
            "HiER [HER & PER]": ((0.98, 0.78, 0.37), (0.99, 0.78, 0.37), (0.99, 0.78, 0.37), (0.02, 0.22, 0.63), (1.00, 0.83, 0.39), (0.01, 0.05, 0.02)),
            "ISE": ((0.85, 0.45, 0.25), (0.85, 0.45, 0.25), (0.86, 0.45, 0.25), (0.15, 0.55, 0.75), (0.95, 0.47, 0.30), (0.06, 0.02, 0.03)),
            "ISE [HER]": ((1.00, 0.45, 0.42), (1.00, 0.45, 0.43), (1.00, 0.45, 0.43), (0.00, 0.55, 0.58), (1.00, 0.52, 0.53), (0.01, 0.03, 0.04)),
            "ISE [PER]": ((0.83, 0.44, 0.31), (0.83, 0.44, 0.30), (0.83, 0.44, 0.30), (0.17, 0.56, 0.69), (0.89, 0.52, 0.36), (0.04, 0.04, 0.03)),
            "ISE [HER & PER]": ((0.99, 0.46, 0.39), (1.00, 0.46, 0.38), (1.00, 0.46, 0.39), (0.01, 0.54, 0.61), (1.00, 0.50, 0.44), (0.01, 0.03, 0.03)),
            "HiER+": ((0.98, 0.53, 0.33), (0.99, 0.48, 0.32), (0.99, 0.49, 0.32), (0.02, 0.47, 0.67), (1.00, 0.76, 0.39), (0.01, 0.12, 0.03)),
            "HiER+ [HER]": ((1.00, 0.83, 0.69), (1.00, 0.81, 0.74), (1.00, 0.82, 0.71), (0.00, 0.17, 0.31), (1.00, 0.95, 0.90), (0.00, 0.05, 0.14)),
            "HiER+ [PER]": ((0.98, 0.51, 0.41), (0.98, 0.49, 0.40), (0.98, 0.50, 0.40), (0.02, 0.49, 0.59), (1.00, 0.65, 0.50), (0.02, 0.07, 0.05)),
            "HiER+ [HER & PER]": ((1.00, 0.84, 0.47), (1.00, 0.86, 0.45), (1.00, 0.85, 0.46), (0.00, 0.16, 0.53), (1.00, 0.88, 0.55), (0.00, 0.05, 0.06)),
        },
    },
    # Table 6 (Fetch, SAC). The paper ran FetchPush-v2 / FetchSlide-v2 / FetchPickAndPlace-v2; we run the
    # same tasks as -v4 (current gymnasium-robotics), so its v2 numbers are keyed by our v4 ids.
    "Tab. 6": {
        "tasks": ("FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4"),
        "paper_tasks": ("FetchPush-v2", "FetchSlide-v2", "FetchPickAndPlace-v2"),
        "rows": {
            "Baseline": ((0.12, 0.02, 0.08), (0.12, 0.02, 0.08), (0.12, 0.02, 0.08), (0.88, 0.98, 0.92), (0.14, 0.04, 0.10), (0.01, 0.01, 0.01)),
            "Baseline [HER]": ((0.92, 0.23, 0.24), (0.93, 0.22, 0.23), (0.92, 0.22, 0.24), (0.08, 0.77, 0.76), (0.98, 0.39, 0.30), (0.05, 0.07, 0.04)),
            "HiER": ((0.76, 0.56, 0.32), (0.93, 0.55, 0.17), (0.83, 0.56, 0.26), (0.24, 0.44, 0.68), (1.00, 0.80, 0.76), (0.29, 0.13, 0.22)),
            "HiER [HER]": ((0.98, 0.35, 0.73), (0.99, 0.36, 0.77), (0.98, 0.36, 0.73), (0.02, 0.65, 0.27), (1.00, 0.39, 0.93), (0.02, 0.03, 0.14)),
        },
    },
    # Table 7 (PointMaze, SAC, gamma = 1). In the text file the HER/HiER marks of the rows are garbled
    # ("- -", "- ✓", "- ✓", "✓ ✓"); the rows are taken by their block (two Baselines rows, then two HiER rows,
    # without then with HER, as in Tables 2 and 6), which the text confirms: "HiER [HER] outperforms
    # Baseline [HER] by 0.2 IQM score, rising from 0.69 to 0.89" on PointMaze-S-v3.
    "Tab. 7": {
        "tasks": ("PointMaze-Wall-v3", "PointMaze-S-v3"),
        "rows": {
            "Baseline": ((0.94, 0.05), (1.00, 0.00), (1.00, 0.00), (0.06, 0.95), (1.00, 0.46), (0.19, 0.14)),
            "Baseline [HER]": ((0.97, 0.61), (1.00, 0.76), (0.99, 0.69), (0.03, 0.39), (1.00, 1.00), (0.05, 0.36)),
            "HiER": ((1.00, 0.05), (1.00, 0.00), (1.00, 0.00), (0.00, 0.95), (1.00, 0.28), (0.00, 0.11)),
            "HiER [HER]": ((1.00, 0.80), (1.00, 0.91), (1.00, 0.89), (0.00, 0.20), (1.00, 1.00), (0.01, 0.29)),
        },
    },
    # Table 9 (Panda-Gym, TD3 and DDPG; rows DDPG Baseline, DDPG HiER+, TD3 Baseline, TD3 HiER+), all without
    # HER: the authors' run names are td3_nocl_noher_nohier vs td3_selfpaced_noher_predefined (their
    # results/plot_stat.py), as benchmarks/run.py's table9 preset runs them. The table is garbled in the text file: each row has 12 cells, of which the
    # first six are Mean, Median, IQM, OG, Max, Std as in Table 4 (OG = 1 - Mean holds for every task of every
    # row), the other six are repeats of cells of other rows and are ignored. The TD3 HiER+ Std cell
    # (0.28 0.16 0.01) repeats TD3 Baseline's and cannot be its own (with Mean 0.28 and Max 0.35 on
    # PickAndPlace, the std over 10 runs is at least 0.023, not 0.01), so it is left out.
    "Tab. 9": {
        "tasks": ("PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"),
        "rows": {
            "DDPG Baseline": ((0.25, 0.56, 0.08), (0.23, 0.56, 0.08), (0.24, 0.56, 0.08), (0.75, 0.44, 0.92), (0.42, 0.74, 0.11), (0.08, 0.11, 0.01)),
            "DDPG HiER+": ((0.43, 0.63, 0.13), (0.32, 0.68, 0.12), (0.38, 0.68, 0.12), (0.57, 0.37, 0.87), (0.91, 0.83, 0.20), (0.27, 0.22, 0.03)),
            "TD3 Baseline": ((0.40, 0.27, 0.09), (0.28, 0.36, 0.09), (0.36, 0.30, 0.09), (0.60, 0.73, 0.91), (0.86, 0.44, 0.11), (0.28, 0.16, 0.01)),
            "TD3 HiER+": ((0.93, 0.53, 0.28), (0.94, 0.56, 0.30), (0.94, 0.54, 0.29), (0.07, 0.47, 0.72), (0.99, 0.63, 0.35), (None, None, None)),
        },
    },
}

# our env id -> the paper's env id (they differ for Fetch only)
PAPER_ENV_NAMES = {
    env: paper_env
    for spec in _PAPER_TABLES_RAW.values()
    for env, paper_env in zip(spec["tasks"], spec.get("paper_tasks", spec["tasks"]))
}
PAPER_ENV_NOTES = {
    env: f"the paper ran {paper_env}; we run {env} (same task, current gymnasium-robotics) and compare with its"
    f" {paper_env} numbers"
    for env, paper_env in PAPER_ENV_NAMES.items()
    if env != paper_env
}


def _paper_results() -> Tuple[Dict[str, Dict[str, Dict[str, Optional[float]]]], Dict[str, Dict[str, str]]]:
    """{env: {label: {column: value}}} and {env: {label: table}} from the row-wise tables above."""
    results: Dict[str, Dict[str, Dict[str, Optional[float]]]] = {}
    sources: Dict[str, Dict[str, str]] = {}
    for table, spec in _PAPER_TABLES_RAW.items():
        for label, cols in spec["rows"].items():
            assert len(cols) == len(PAPER_COLUMNS), (table, label)
            for t, env in enumerate(spec["tasks"]):
                assert label not in results.get(env, {}), (table, env, label)
                results.setdefault(env, {})[label] = {c: cols[i][t] for i, c in enumerate(PAPER_COLUMNS)}
                sources.setdefault(env, {})[label] = table
    return results, sources


# PAPER_RESULTS["PandaSlide-v3"]["HiER [HER]"]["iqm"] == 0.81; PAPER_TABLE_OF[env][label] == "Tab. 4"
PAPER_RESULTS, PAPER_TABLE_OF = _paper_results()


# ----------------------------------------------------------------------------- statistics


@contextlib.contextmanager
def seeded_global_rng(seed: int):
    """rliable's bootstraps use np.random's global state: seed it, restore it afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def _rliable():
    from rliable import library, metrics  # noqa: WPS433 (imported lazily: heavy, optional)

    return library, metrics


def _median_of_runs(scores: np.ndarray) -> float:
    return float(np.median(scores))


METRIC_KEYS = ("iqm", "mean", "median", "og")


def per_env_metric_fn(scores: np.ndarray) -> np.ndarray:
    """scores: (runs x 1). IQM, mean, median over runs, optimality gap (gamma=1)."""
    _, metrics = _rliable()
    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            _median_of_runs(scores),
            metrics.aggregate_optimality_gap(scores, 1.0),
        ]
    )


def aggregate_metric_fn(scores: np.ndarray) -> np.ndarray:
    """scores: (runs x tasks). rliable's IQM, mean, median (of task means), optimality gap."""
    _, metrics = _rliable()
    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_median(scores),
            metrics.aggregate_optimality_gap(scores, 1.0),
        ]
    )


def interval_estimates(
    score_dict: Dict[str, np.ndarray], func: Callable[[np.ndarray], np.ndarray], reps: int, seed: int
) -> Tuple[Dict[str, np.ndarray], Dict[str, np.ndarray]]:
    """rliable stratified bootstrap, one seeded call per key (so results do not depend on order)."""
    library, _ = _rliable()
    points, cis = {}, {}
    for key, scores in score_dict.items():
        with seeded_global_rng(seed):
            p, c = library.get_interval_estimates(
                {key: np.asarray(scores, dtype=np.float64)},
                func,
                reps=reps,
                confidence_interval_size=0.95,
                method="percentile",
            )
        points[key] = np.asarray(p[key], dtype=np.float64)
        cis[key] = np.asarray(c[key], dtype=np.float64)
    return points, cis


def _est(point: float, lo: float, hi: float) -> Dict[str, Any]:
    return {"point": float(point), "ci": [float(lo), float(hi)]}


def _metrics_dict(point: np.ndarray, ci: np.ndarray) -> Dict[str, Any]:
    return {k: _est(point[i], ci[0, i], ci[1, i]) for i, k in enumerate(METRIC_KEYS)}


def _score_matrix(runs_by_env: Dict[str, List[Run]], envs: Sequence[str], metric: str) -> Tuple[np.ndarray, int]:
    """(runs x tasks) matrix over ``envs``, truncated to the smallest run count (runs sorted by seed)."""
    n = min(len(runs_by_env[e]) for e in envs)
    cols = [[r.score(metric) for r in sorted(runs_by_env[e], key=_run_sort_key)[:n]] for e in envs]
    return np.asarray(cols, dtype=np.float64).T.reshape(n, len(envs)), n


def default_pairs(config_args: Dict[str, Dict[str, Any]]) -> List[Tuple[str, str]]:
    """Every non-baseline config vs each Baseline config with the same algo and components."""
    pairs = []
    for label, args in config_args.items():
        if algorithm_name(args) == "Baseline":
            continue
        fam = (str(args.get("algo", "sac") or "sac").lower(), tuple(components(args)))
        for other, oargs in config_args.items():
            ofam = (str(oargs.get("algo", "sac") or "sac").lower(), tuple(components(oargs)))
            if algorithm_name(oargs) == "Baseline" and ofam == fam:
                pairs.append((label, other))
    return pairs


def parse_pair(text: str) -> Tuple[str, str]:
    parts = text.split(PAIR_SEPARATOR)
    if len(parts) != 2 or not parts[0].strip() or not parts[1].strip():
        raise ReportError(f"--pair expects 'X{PAIR_SEPARATOR}Y', got {text!r}")
    return parts[0].strip(), parts[1].strip()


def learning_curve(runs: Sequence[Run], grid: np.ndarray, reps: int, seed: int):
    """Mean success on ``grid`` with 95% percentile bootstrap CIs over runs.

    Each run is linearly interpolated between its own evaluation steps and is only used inside
    [its first step, its last step] (no extrapolation), so unfinished runs shorten nothing but
    stop contributing after their last evaluation.
    """
    mat = np.full((len(runs), grid.size), np.nan)
    for i, r in enumerate(runs):
        inside = (grid >= r.steps[0]) & (grid <= r.steps[-1])
        mat[i, inside] = np.interp(grid[inside], r.steps, r.success)
    avail = ~np.isnan(mat)
    count = avail.sum(axis=0)
    mean = np.full(grid.size, np.nan)
    lo = np.full(grid.size, np.nan)
    hi = np.full(grid.size, np.nan)
    rng = np.random.default_rng(seed)
    # columns with the same set of available runs are bootstrapped together (exact per-column resampling)
    patterns: Dict[bytes, List[int]] = {}
    for j in range(grid.size):
        if count[j]:
            patterns.setdefault(avail[:, j].tobytes(), []).append(j)
    for cols_list in patterns.values():
        cols = np.asarray(cols_list)
        rows = np.flatnonzero(avail[:, cols[0]])
        sub = mat[np.ix_(rows, cols)]
        mean[cols] = sub.mean(axis=0)
        idx = rng.integers(0, rows.size, size=(reps, rows.size))
        boot = sub[idx].mean(axis=1)  # (reps, cols)
        lo[cols], hi[cols] = np.percentile(boot, [2.5, 97.5], axis=0)
    return mean, lo, hi, count


def curve_grid(runs: Sequence[Run], max_points: int = 200) -> np.ndarray:
    steps = np.unique(np.concatenate([r.steps for r in runs]))
    if steps.size > max_points:
        steps = np.linspace(steps[0], steps[-1], max_points)
    return steps


# ----------------------------------------------------------------------------- report building


def matched_budget(by_label: Dict[str, List[Run]]) -> int:
    """The largest evaluation step that at least one run of every config has reached."""
    return min(max(r.last_step for r in group) for group in by_label.values())


def truncate_run(run: Run, step: int) -> Run:
    """``run`` with its evaluations after ``step`` left out (what it had scored by then)."""
    keep = run.steps <= step
    return dataclasses.replace(
        run, steps=run.steps[keep], success=run.success[keep], returns=run.returns[keep], lengths=run.lengths[keep]
    )


def env_entries(
    by_label: Dict[str, List[Run]],
    configs: Sequence[str],
    metric: str,
    reps: int,
    seed: int,
    notes: Optional[List[str]],
) -> Dict[str, Any]:
    """Per-config statistics of one env's runs (each list sorted by seed); problems are appended to ``notes``."""
    notes = notes if notes is not None else []
    labels = [c for c in configs if c in by_label]
    env = by_label[labels[0]][0].env_id
    scores = {label: np.array([[r.score(metric)] for r in by_label[label]]) for label in labels}
    points, cis = interval_estimates(scores, per_env_metric_fn, reps, seed)
    out: Dict[str, Any] = {}
    for label in labels:
        group = by_label[label]
        max_evals = max(r.n_evals for r in group)
        seeds = [r.seed for r in group]
        dup = sorted({s for s in seeds if s is not None and seeds.count(s) > 1})
        if dup:
            notes.append(f"{env} / {label}: duplicate seeds {dup}")
        x = scores[label][:, 0]
        out[label] = {
            "n_runs": len(group),
            "seeds": seeds,
            "budget": int(max(r.last_step for r in group)),
            "max_evals": int(max_evals),
            "n_unfinished": sum(not r.finished for r in group),
            "n_short": sum(r.n_evals < max_evals for r in group),
            **_metrics_dict(points[label], cis[label]),
            "max": float(np.max(x)),
            "std": float(np.std(x)),
            "mean_best_success": float(np.mean([r.best_success for r in group])),
            "mean_last_success": float(np.mean([r.last_success for r in group])),
            "mean_last_return": float(np.nanmean([r.last_return for r in group]))
            if any(math.isfinite(r.last_return) for r in group)
            else math.nan,
            "runs": [
                {
                    "path": r.path,
                    "seed": r.seed,
                    "n_evals": r.n_evals,
                    "last_step": r.last_step,
                    "finished": r.finished,
                    "short": r.n_evals < max_evals,
                    "best_success": r.best_success,
                    "last_success": r.last_success,
                    "last_return": r.last_return,
                }
                for r in group
            ],
        }
        for r in group:
            if not r.finished or r.n_evals < max_evals:
                why = []
                if not r.finished:
                    why.append("no summary.json")
                if r.n_evals < max_evals:
                    why.append(f"{r.n_evals}/{max_evals} evaluations")
                notes.append(f"{env} / {label} seed {r.seed}: unfinished ({', '.join(why)}) - `{r.path}`")
    return out


def build_summary(
    runs: Sequence[Run],
    metric: str = "best",
    reps: int = 2000,
    seed: int = 0,
    pairs: Optional[Sequence[Tuple[str, str]]] = None,
    notes: Optional[List[str]] = None,
) -> Dict[str, Any]:
    if metric not in ("best", "last"):
        raise ReportError(f"--metric must be 'best' or 'last', got {metric!r}")
    if reps < 1:
        raise ReportError("--reps must be positive")
    if not runs:
        raise ReportError("no runs to report")
    notes = list(notes or [])

    groups: Dict[str, Dict[str, List[Run]]] = {}
    config_args: Dict[str, Dict[str, Any]] = {}
    for r in runs:
        groups.setdefault(r.env_id, {}).setdefault(r.label, []).append(r)
        config_args.setdefault(r.label, r.args)
    configs = sorted(config_args, key=lambda lbl: config_sort_key(lbl, config_args[lbl]))
    envs = sorted(groups)

    env_out: Dict[str, Any] = {}
    matched: Dict[str, Any] = {}
    for env in envs:
        for label in groups[env]:
            groups[env][label] = sorted(groups[env][label], key=_run_sort_key)
        env_out[env] = env_entries(groups[env], configs, metric, reps, seed, notes)
        budget = matched_budget(groups[env])
        if any(r.last_step != budget for g in groups[env].values() for r in g):
            cut = {label: [truncate_run(r, budget) for r in g if r.last_step >= budget] for label, g in groups[env].items()}
            left_out = [(label, r) for label, g in groups[env].items() for r in g if r.last_step < budget]
            for label, r in left_out:
                notes.append(
                    f"{env} / {label} seed {r.seed}: left out of the matched-budget table ({r.last_step:,} of"
                    f" {budget:,} steps)"
                )
            matched[env] = {
                "budget": budget,
                "n_left_out": len(left_out),
                "entries": env_entries(cut, configs, metric, reps, seed, None),
            }

    # across envs, per config
    agg_scores, agg_meta = {}, {}
    for label in configs:
        cenvs = [e for e in envs if label in groups[e]]
        mat, n = _score_matrix({e: groups[e][label] for e in cenvs}, cenvs, metric)
        agg_scores[label] = mat
        agg_meta[label] = {"envs": cenvs, "n_envs": len(cenvs), "runs_per_env": n}
        if any(len(groups[e][label]) != n for e in cenvs):
            notes.append(
                f"aggregate / {label}: unequal run counts across envs, the first {n} runs (by seed) of each env are used"
            )
    apoints, acis = interval_estimates(agg_scores, aggregate_metric_fn, reps, seed)
    env_sets = {tuple(m["envs"]) for m in agg_meta.values()}
    if len(env_sets) > 1:
        notes.append("aggregate: configs were not run on the same set of envs; compare aggregates with care")
    aggregate = {
        label: {
            **agg_meta[label],
            **_metrics_dict(apoints[label], acis[label]),
            "mean_last_success": float(
                np.mean([r.last_success for e in agg_meta[label]["envs"] for r in groups[e][label]])
            ),
        }
        for label in configs
    }

    # probability of improvement
    if pairs is None:
        pairs = default_pairs({c: config_args[c] for c in configs})
    library, metrics = _rliable()
    poi = []
    for x_label, y_label in pairs:
        missing = [lbl for lbl in (x_label, y_label) if lbl not in config_args]
        if missing:
            notes.append(f"P(improvement) {x_label} vs {y_label}: no runs for {', '.join(missing)}")
            continue
        common = [e for e in envs if x_label in groups[e] and y_label in groups[e]]
        if not common:
            notes.append(f"P(improvement) {x_label} vs {y_label}: no env in common, skipped")
            continue
        mx, nx = _score_matrix({e: groups[e][x_label] for e in common}, common, metric)
        my, ny = _score_matrix({e: groups[e][y_label] for e in common}, common, metric)
        with seeded_global_rng(seed):
            p, c = library.get_interval_estimates(
                {"pair": [mx, my]}, metrics.probability_of_improvement, reps=reps, method="percentile"
            )
        ci = np.asarray(c["pair"], dtype=np.float64).reshape(2)
        poi.append(
            {"x": x_label, "y": y_label, "envs": common, "runs_x": nx, "runs_y": ny, **_est(p["pair"], ci[0], ci[1])}
        )

    # performance profile (run-score distribution over all runs and envs)
    tau = np.linspace(0.0, 1.0, 101)
    with seeded_global_rng(seed):
        prof, prof_ci = library.create_performance_profile(agg_scores, tau, reps=reps)
    profile = {
        "tau": tau.tolist(),
        "profiles": {
            label: {
                "point": np.asarray(prof[label]).tolist(),
                "ci_low": np.asarray(prof_ci[label][0]).tolist(),
                "ci_high": np.asarray(prof_ci[label][1]).tolist(),
            }
            for label in configs
        },
    }

    return {
        "protocol": {
            "metric": metric,
            "score": "best evaluation success rate of each run" if metric == "best" else "last evaluation success rate of each run",
            "reps": reps,
            "seed": seed,
            "confidence": 0.95,
            "ci_method": "rliable stratified bootstrap, percentile, no task bootstrap",
            "og_target": 1.0,
            "std": "population std (ddof=0) over runs",
        },
        "n_runs": len(runs),
        "envs_order": envs,
        "configs_order": configs,
        "envs": env_out,
        "aggregate": aggregate,
        "probability_of_improvement": poi,
        "performance_profile": profile,
        "matched": matched,
        "paper_comparison": paper_comparison(
            {env: matched[env]["entries"] if env in matched else env_out[env] for env in envs},
            configs,
            config_args,
            metric,
            {env: m["budget"] for env, m in matched.items()},
        ),
        "notes": notes,
        "images": {},
    }


# ----------------------------------------------------------------------------- against the paper


def _competition_ranks(values: Dict[str, float]) -> Dict[str, int]:
    """1 = highest; equal values share the best rank ("1, 1, 3")."""
    return {k: 1 + sum(other > v for other in values.values()) for k, v in values.items()}


def _ci_overlap(a: Sequence[float], b: Sequence[float]) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]


def _sign(x: float) -> int:
    return 0 if x == 0 else (1 if x > 0 else -1)


def _span(values: Sequence[int], fmt: Callable[[int], str] = str) -> str:
    lo, hi = min(values), max(values)
    return fmt(lo) if lo == hi else f"{fmt(lo)}-{fmt(hi)}"


def _pair_text(p: Dict[str, Any]) -> str:
    a, b = p["a"], p["b"]
    if p["paper_order"] == 0:
        text = f"{a} = {b}: paper tie"
        if not (p["tie_within_ci"] or p["one_run"]):
            hi, lo = (a, b) if p["our_order"] > 0 else (b, a)
            text += f", ours resolved {hi} > {lo}"
    else:
        hi, lo = (a, b) if p["paper_order"] > 0 else (b, a)
        text = f"{hi} > {lo}: {p['verdict']}"
    if p["tie_within_ci"]:
        text += " (tie within CI)"
    elif p["one_run"]:
        text += " (one run: not resolved)"
    return text


def paper_comparison(
    env_out: Dict[str, Dict[str, Any]],
    configs: Sequence[str],
    config_args: Dict[str, Dict[str, Any]],
    metric: str,
    matched_budgets: Optional[Dict[str, int]] = None,
) -> Dict[str, Any]:
    """Our per-env IQMs next to the paper's (PAPER_RESULTS), with rank and pairwise-order checks.

    ``env_out`` of an env whose runs reached different budgets should hold the statistics at their matched
    budget (``matched_budgets[env]``: the largest step a run of every config reached), so that configs are
    ordered on equal steps, not a finished run against one that is halfway.

    Ranks and pairs are computed among the configs that both we and the paper have on an env, within one base
    algorithm (SAC configs with SAC configs, TD3 with TD3, ...: the paper's tables rank them separately).
    A pair *agrees* when our IQM point estimates are ordered as the paper's (strictly); pairs the paper has equal
    (same IQM to its 2 decimals) are "paper tie". ``tie_within_ci``: our two 95% CIs overlap, so our seeds do not
    resolve the order; ``one_run``: one of the two configs has a single run, whose CI [x, x] resolves nothing.
    """
    out: Dict[str, Any] = {}
    for env, entries in env_out.items():
        paper_env = PAPER_RESULTS.get(env, {})
        labels = [c for c in configs if c in entries]
        algo_of = {c: str(config_args[c].get("algo", "sac") or "sac").lower() for c in labels}
        common = [c for c in labels if paper_env.get(c, {}).get("iqm") is not None]
        our_rank: Dict[str, int] = {}
        paper_rank: Dict[str, int] = {}
        pairs: List[Dict[str, Any]] = []
        for algo in sorted({algo_of[c] for c in common}, key=lambda a: (ALGO_ORDER.get(a, 9), a)):
            group = [c for c in common if algo_of[c] == algo]
            our_rank.update(_competition_ranks({c: entries[c]["iqm"]["point"] for c in group}))
            paper_rank.update(_competition_ranks({c: paper_env[c]["iqm"] for c in group}))
            for i, a in enumerate(group):
                for b in group[i + 1 :]:
                    ea, eb = entries[a]["iqm"], entries[b]["iqm"]
                    po = _sign(paper_env[a]["iqm"] - paper_env[b]["iqm"])
                    oo = _sign(ea["point"] - eb["point"])
                    verdict = "paper tie" if po == 0 else ("agrees" if oo == po else "disagrees")
                    pairs.append(
                        {
                            "algo": algo,
                            "a": a,
                            "b": b,
                            "paper_iqm": [paper_env[a]["iqm"], paper_env[b]["iqm"]],
                            "our_iqm": [ea["point"], eb["point"]],
                            "paper_order": po,
                            "our_order": oo,
                            "verdict": verdict,
                            "agrees": verdict == "agrees",
                            "tie_within_ci": _ci_overlap(ea["ci"], eb["ci"]),
                            # a config with one run has a degenerate CI [x, x]: it cannot resolve an order
                            "one_run": min(env_out[env][a]["n_runs"], env_out[env][b]["n_runs"]) < 2,
                        }
                    )
        rows = [
            {
                "config": c,
                "algo": algo_of[c],
                "n_runs": entries[c]["n_runs"],
                "budget": entries[c]["budget"],
                "iqm": entries[c]["iqm"],
                "paper_iqm": paper_env.get(c, {}).get("iqm"),
                "paper_table": PAPER_TABLE_OF.get(env, {}).get(c) if c in common else None,
                "our_rank": our_rank.get(c),
                "paper_rank": paper_rank.get(c),
            }
            for c in labels
        ]
        counts = {v: sum(p["verdict"] == v for p in pairs) for v in ("agrees", "disagrees", "paper tie")}
        n_tie = sum(p["tie_within_ci"] for p in pairs)
        n_one = sum(p["one_run"] and not p["tie_within_ci"] for p in pairs)
        if not paper_env:
            sentence = f"The paper reports no numbers for {env}: no ordering to check."
        elif not pairs:
            sentence = (
                f"On {env} fewer than two of our configs (of one algorithm) have a paper number: no ordering to check."
            )
        else:
            def verb(n: int, one: str, many: str) -> str:
                return f"{n} {one if n == 1 else many}"

            parts = [verb(counts["agrees"], "agrees", "agree"), verb(counts["disagrees"], "disagrees", "disagree")]
            if counts["paper tie"]:
                parts.append(verb(counts["paper tie"], "is tied", "are tied") + " in the paper")
            n = len(pairs)
            at = ""
            if env in (matched_budgets or {}):
                at = f" at the matched budget of {matched_budgets[env]:,} steps"
            sentence = (
                f"On {env}{at}, our IQM order of the {verb(n, 'pair', 'pairs')} of configs we share with the paper:"
                f" {', '.join(parts)}; {n_tie} of the {n} {'is a tie' if n_tie == 1 else 'are ties'} within our 95%"
                " CIs (not resolved by our seeds)"
                + (f"; {n_one} more {'rests' if n_one == 1 else 'rest'} on one run of a config (a degenerate CI:"
                   " not resolved either)" if n_one else "")
                + ": " + "; ".join(_pair_text(p) for p in pairs) + "."
            )
        budgets = [r["budget"] for r in rows]
        seeds = [r["n_runs"] for r in rows]
        if min(budgets) == max(budgets) == PAPER_STEPS and min(seeds) >= PAPER_SEEDS:
            caveat = f"Caveat: our budget ({PAPER_STEPS:,} steps) and seeds ({_span(seeds)}) match the paper's."
        else:
            caveat = (
                f"Caveat: our budget is {_span(budgets, lambda b: f'{b:,}')} steps"
                f" ({_span(budgets, lambda b: f'{b / PAPER_STEPS:.1%}')} of the paper's {PAPER_STEPS:,})"
                f" and our seeds are {_span(seeds)} per config (the paper's: {PAPER_SEEDS});"
                " the paper's numbers are at its full budget, so orderings seen with less need not hold there."
            )
        if metric != "best":
            caveat += f" Our score here is the {metric} evaluation success rate, the paper's the best."
        out[env] = {
            "matched_budget": (matched_budgets or {}).get(env),
            "paper_env": PAPER_ENV_NAMES.get(env),
            "note": PAPER_ENV_NOTES.get(env),
            "rows": rows,
            "pairs": pairs,
            "n_pairs": len(pairs),
            "n_agree": counts["agrees"],
            "n_disagree": counts["disagrees"],
            "n_paper_tie": counts["paper tie"],
            "n_tie_within_ci": n_tie,
            "n_one_run": n_one,
            "sentence": sentence,
            "caveat": caveat,
        }
    return {
        "paper": {
            "source": PAPER_CITATION,
            "steps": PAPER_STEPS,
            "seeds": PAPER_SEEDS,
            "score": "best evaluation success rate of each run",
            "statistic": "IQM over runs",
        },
        "metric": metric,
        "envs": out,
    }


# ----------------------------------------------------------------------------- plots


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "env"


def _colors(configs: Sequence[str]) -> Dict[str, Any]:
    import seaborn as sns

    palette = sns.color_palette("colorblind" if len(configs) <= 10 else "tab20", n_colors=max(len(configs), 1))
    return dict(zip(configs, palette))


def make_plots(summary: Dict[str, Any], runs: Sequence[Run], out_dir: str, reps: int, seed: int) -> Dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    configs = summary["configs_order"]
    colors = _colors(configs)
    images: Dict[str, Any] = {"curves": {}}
    by_env: Dict[str, Dict[str, List[Run]]] = {}
    for r in runs:
        by_env.setdefault(r.env_id, {}).setdefault(r.label, []).append(r)

    for env in summary["envs_order"]:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for label in configs:
            group = sorted(by_env[env].get(label, []), key=_run_sort_key)
            if not group:
                continue
            grid = curve_grid(group)
            mean, lo, hi, _ = learning_curve(group, grid, reps, seed)
            ax.plot(grid, mean, color=colors[label], label=f"{label} (n={len(group)})", linewidth=1.8)
            ax.fill_between(grid, lo, hi, color=colors[label], alpha=0.2, linewidth=0)
        ax.set_title(f"{env}: evaluation success rate (mean, 95% bootstrap CI)")
        ax.set_xlabel("global step")
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if len(configs) > 6:
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
        else:
            ax.legend(fontsize="small", loc="best")
        name = f"curves_{_safe_name(env)}.png"
        fig.savefig(os.path.join(out_dir, name), dpi=110, bbox_inches="tight")
        plt.close(fig)
        images["curves"][env] = name

    points = {c: np.array([summary["aggregate"][c][k]["point"] for k in METRIC_KEYS]) for c in configs}
    cis = {
        c: np.array([[summary["aggregate"][c][k]["ci"][i] for k in METRIC_KEYS] for i in (0, 1)]) for c in configs
    }
    fig, _ = plot_utils.plot_interval_estimates(
        points,
        cis,
        metric_names=["IQM", "Mean", "Median", "Optimality Gap"],
        algorithms=configs,
        colors=colors,
        xlabel=f"success rate ({summary['protocol']['metric']} of each run)",
        row_height=0.55,
        # figure coordinates: about 0.8 inch below the bottom of the axes, whatever the figure height
        xlabel_y_coordinate=matplotlib.rcParams["figure.subplot.bottom"] - 0.8 / (0.55 * len(configs)),
    )
    fig.savefig(os.path.join(out_dir, "aggregate_intervals.png"), dpi=110, bbox_inches="tight")
    plt.close(fig)
    images["aggregate"] = "aggregate_intervals.png"

    prof = summary["performance_profile"]
    tau = np.asarray(prof["tau"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_utils.plot_performance_profiles(
        {c: np.asarray(prof["profiles"][c]["point"]) for c in configs},
        tau,
        performance_profile_cis={
            c: (np.asarray(prof["profiles"][c]["ci_low"]), np.asarray(prof["profiles"][c]["ci_high"])) for c in configs
        },
        colors=colors,
        xlabel=r"success rate ($\tau$)",
        ylabel=r"fraction of runs with score $> \tau$",
        ax=ax,
    )
    if len(configs) > 6:
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    else:
        ax.legend(fontsize="small", loc="best")
    fig.savefig(os.path.join(out_dir, "performance_profile.png"), dpi=110, bbox_inches="tight")
    plt.close(fig)
    images["profile"] = "performance_profile.png"

    if summary["probability_of_improvement"]:
        poi = summary["probability_of_improvement"]
        est = {f"{p['x']}{_POI_SEP}{p['y']}": p["point"] for p in poi}
        ci = {f"{p['x']}{_POI_SEP}{p['y']}": np.asarray(p["ci"]) for p in poi}
        fig, ax = plt.subplots(figsize=(5, 0.6 * len(poi) + 1.2))
        plot_utils.plot_probability_of_improvement(
            est, ci, pair_separator=_POI_SEP, ax=ax, xticks=[0.0, 0.25, 0.5, 0.75, 1.0]
        )
        fig.savefig(os.path.join(out_dir, "probability_of_improvement.png"), dpi=110, bbox_inches="tight")
        plt.close(fig)
        images["poi"] = "probability_of_improvement.png"
    return images


# ----------------------------------------------------------------------------- markdown


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _fmt_est(e: Dict[str, Any], digits: int = 3) -> str:
    return f"{_fmt(e['point'], digits)} [{_fmt(e['ci'][0], digits)}, {_fmt(e['ci'][1], digits)}]"


def _fmt_metrics(e: Dict[str, Any]) -> List[str]:
    """IQM, mean, median and OG of one entry, each as 'point [low, high]'."""
    return [_fmt_est(e[k]) for k in METRIC_KEYS]


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> List[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return lines


def _env_rows(entries: Dict[str, Any], configs: Sequence[str]) -> List[List[str]]:
    rows = []
    for label in configs:
        e = entries.get(label)
        if e is None:
            continue
        seeds = str(e["n_runs"])
        flags = []
        if e["n_unfinished"]:
            flags.append(f"{e['n_unfinished']} unfinished")
        if e["n_short"]:
            flags.append(f"{e['n_short']} short")
        if flags:
            seeds += " (" + ", ".join(flags) + ")"
        rows.append(
            [
                label,
                seeds,
                f"{e['budget']:,}",
                *_fmt_metrics(e),
                _fmt(e["max"]),
                _fmt(e["std"]),
                _fmt(e["mean_last_success"]),
                _fmt(e["mean_last_return"], 2),
            ]
        )
    return rows


def render_markdown(summary: Dict[str, Any], image_prefix: str = "", level: int = 2) -> str:
    """Markdown tables (+ image links, each prefixed by ``image_prefix``)."""
    h = "#" * level
    proto = summary["protocol"]
    what = "best" if proto["metric"] == "best" else "last"
    out: List[str] = []
    out.append(
        f"Score of a run: its **{what}** evaluation success rate"
        + (" (paper protocol)." if what == "best" else ".")
        + f" Point estimates with 95% stratified-bootstrap CIs (rliable, {proto['reps']} reps, seed {proto['seed']})."
        " OG = optimality gap to a success rate of 1.0 (lower is better). Last success / last return: mean over runs"
        " of the final evaluation. Std is over runs (ddof=0). Runs marked unfinished have no summary.json or fewer"
        " evaluations than the longest run of their group."
    )
    out.append("")
    header = [
        "Config",
        "Seeds",
        "Budget",
        f"IQM ({what})",
        f"Mean ({what})",
        f"Median ({what})",
        f"OG ({what})",
        "Max",
        "Std",
        "Last success",
        "Last return",
    ]
    for env in summary["envs_order"]:
        out.append(f"{h} {env}")
        out.append("")
        out += _table(header, _env_rows(summary["envs"][env], summary["configs_order"]))
        m = summary.get("matched", {}).get(env)
        if m:
            out += [
                "",
                f"At the matched budget of {m['budget']:,} steps (the largest step that a run of every config of"
                f" {env} has reached; later evaluations left out"
                + (f", and {m['n_left_out']} shorter run(s), see the notes" if m["n_left_out"] else "")
                + "):",
                "",
            ]
            out += _table(header, _env_rows(m["entries"], summary["configs_order"]))
        curve = summary["images"].get("curves", {}).get(env)
        if curve:
            out += ["", f"![{env} learning curves]({image_prefix}{curve})"]
        out.append("")

    out.append(f"{h} Aggregate across envs")
    out.append("")
    out.append(
        "rliable aggregates over all runs and envs of a config (median = median of per-env means);"
        " runs/env is the number of runs per env used (the smallest count of that config)."
    )
    out.append("")
    rows = []
    for label in summary["configs_order"]:
        a = summary["aggregate"][label]
        rows.append(
            [
                label,
                str(a["n_envs"]),
                str(a["runs_per_env"]),
                *_fmt_metrics(a),
                _fmt(a["mean_last_success"]),
            ]
        )
    out += _table(
        ["Config", "Envs", "Runs/env", f"IQM ({what})", f"Mean ({what})", f"Median ({what})", f"OG ({what})", "Last success"],
        rows,
    )
    for key, alt in (("aggregate", "aggregate metrics"), ("profile", "performance profile")):
        if summary["images"].get(key):
            out += ["", f"![{alt}]({image_prefix}{summary['images'][key]})"]
    out.append("")

    out.append(f"{h} Probability of improvement")
    out.append("")
    if summary["probability_of_improvement"]:
        rows = [
            [p["x"], p["y"], str(len(p["envs"])), f"{p['runs_x']} / {p['runs_y']}", _fmt_est(p)]
            for p in summary["probability_of_improvement"]
        ]
        out += _table(["X", "Y", "Envs", "Runs/env X / Y", "P(X > Y) [95% CI]"], rows)
        if summary["images"].get("poi"):
            out += ["", f"![probability of improvement]({image_prefix}{summary['images']['poi']})"]
    else:
        out.append("No pairs to compare (no Baseline with the same components, or no common env).")
    out.append("")

    out += _render_paper_comparison(summary, level)

    if summary["notes"]:
        out.append(f"{h} Notes")
        out.append("")
        out += [f"- {n}" for n in summary["notes"]]
        out.append("")
    return "\n".join(out).rstrip("\n") + "\n"


def _sci(n: int) -> str:
    """500000 -> '5e5'."""
    e = int(math.floor(math.log10(n))) if n > 0 else 0
    return f"{n / 10 ** e:g}e{e}"


def _render_paper_comparison(summary: Dict[str, Any], level: int) -> List[str]:
    h = "#" * level
    what = "best" if summary["protocol"]["metric"] == "best" else "last"
    pc = summary.get("paper_comparison")
    if not pc:
        return []
    paper = pc["paper"]
    out = [f"{h} Against the paper", ""]
    out.append(
        f"Our IQM of each run's {what} evaluation success rate next to the paper's ({paper['source']}, Tables 4, 6, 7"
        f" and 9: IQM of the best success rate of {paper['seeds']} runs at {paper['steps']:,} steps)."
        " Ranks (1 = highest IQM) and pairwise orders are among the configs of an env that both we and the paper"
        " have, within one base algorithm (SAC with SAC, TD3 with TD3, DDPG with DDPG). A pair agrees when our IQM"
        " point estimates are in the paper's order; \"tie within CI\": our two 95% CIs overlap, so our seeds do not"
        " resolve that order. \"-\": the paper has no number for that config. Where the runs of an env reached"
        " different budgets, the runs are scored at the matched budget (their evaluations up to the largest step that"
        " a run of every config has reached), so that configs are ordered on equal steps."
    )
    out.append("")
    for env in summary["envs_order"]:
        e = pc["envs"].get(env)
        if e is None:
            continue
        out += [f"{h}# {env}", ""]
        if e["note"]:
            out += [f"Note: {e['note']}.", ""]
        if e.get("matched_budget") is not None:
            out += [f"Scored at the matched budget of {e['matched_budget']:,} steps.", ""]
        rows = [
            [
                r["config"],
                str(r["n_runs"]),
                f"{r['budget']:,}",
                _fmt_est(r["iqm"]),
                "-" if r["paper_iqm"] is None else f"{r['paper_iqm']:.2f} ({r['paper_table']})",
                "-" if r["our_rank"] is None else str(r["our_rank"]),
                "-" if r["paper_rank"] is None else str(r["paper_rank"]),
            ]
            for r in e["rows"]
        ]
        header = ["Config", "Seeds", "Budget", f"IQM ({what}) [95% CI]", f"Paper IQM ({_sci(paper['steps'])} steps)"]
        out += _table(header + ["Our rank", "Paper rank"], rows)
        out += ["", e["sentence"], "", e["caveat"], ""]
    return out


def replace_between_markers(text: str, block: str, start: str = START_MARKER, end: str = END_MARKER) -> str:
    """Replace what lies between the markers (kept) with ``block``; everything else is untouched."""
    n_start, n_end = text.count(start), text.count(end)
    if n_start != 1 or n_end != 1:
        raise ReportError(
            f"README must contain exactly one '{start}' and one '{end}' marker (found {n_start} and {n_end})"
        )
    i = text.index(start) + len(start)
    j = text.index(end)
    if j < i:
        raise ReportError(f"'{end}' comes before '{start}' in the README")
    nl = "\r\n" if "\r\n" in text else "\n"
    body = block.replace("\r\n", "\n").strip("\n").replace("\n", nl)
    return text[:i] + nl + body + nl + text[j:]


def update_readme(readme_path: str, block: str) -> None:
    with open(readme_path, encoding="utf-8", newline="") as f:
        text = f.read()
    new = replace_between_markers(text, block)
    with open(readme_path, "w", encoding="utf-8", newline="") as f:
        f.write(new)


def _check_readme(readme_path: str) -> None:
    if not os.path.isfile(readme_path):
        raise ReportError(f"README not found: {readme_path}")
    with open(readme_path, encoding="utf-8", newline="") as f:
        replace_between_markers(f.read(), "")


def _json_clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


# ----------------------------------------------------------------------------- side by side with the authors' code

SIDE_START, SIDE_END = "<!-- side-by-side:start -->", "<!-- side-by-side:end -->"
SIDE_SCORES = {"best": "best success", "auc": "mean success over the evaluations (AUC)"}


def side_by_side(sources: Sequence[Tuple[str, str]], reps: int, seed: int) -> Dict[str, Any]:
    """The runs of several code bases (``sources``: (name, folder), the first one the reference) per (env, config).

    Per (env, config) the runs are scored on their evaluations up to the matched budget (the largest step that
    a run of every source reached; shorter runs are left out and named): each run's best success and its mean
    success over those evaluations (area under the curve), then the IQM over runs with rliable's 95% CIs.
    A source "agrees" with the reference when both of its CIs overlap the reference's."""
    _, metrics = _rliable()
    groups: Dict[Tuple[str, str], Dict[str, List[Run]]] = {}
    for name, root in sources:
        for run_dir in find_run_dirs([root], need="config.json"):
            run = load_run(run_dir)
            if run is not None:
                groups.setdefault((run.env_id, run.label), {}).setdefault(name, []).append(run)
    entries, curves = [], {}
    for (env, config), by_source in sorted(groups.items()):
        budget = matched_budget(by_source)
        entry = {"env_id": env, "config": config, "budget": budget, "rows": {}, "left_out": []}
        for name, _ in sources:
            group = sorted(by_source.get(name, []), key=_run_sort_key)
            entry["left_out"] += [f"{name}: {os.path.basename(r.path)} (evaluated up to {r.last_step:,})"
                                  for r in group if r.last_step < budget]
            kept = [truncate_run(r, budget) for r in group if r.last_step >= budget]
            if not kept:
                continue
            scores = {"best": [[r.best_success] for r in kept], "auc": [[float(r.success.mean())] for r in kept]}
            points, cis = interval_estimates(scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps, seed)
            entry["rows"][name] = {"n_runs": len(kept), **{k: _est(points[k][0], cis[k][0, 0], cis[k][1, 0])
                                                          for k in SIDE_SCORES}}
            curves[(env, config, name)] = kept
        ref = entry["rows"].get(sources[0][0])
        for name, row in entry["rows"].items():
            if ref is not None and name != sources[0][0]:
                row["agrees"] = all(_ci_overlap(row[k]["ci"], ref[k]["ci"]) for k in SIDE_SCORES)
        entries.append(entry)
    return {"sources": [name for name, _ in sources], "entries": entries, "curves": curves}


def plot_side_by_side(side: Dict[str, Any], out_dir: str, reps: int, seed: int) -> None:
    """One learning-curve figure per (env, config): every source's mean success with its 95% bootstrap CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = _colors(side["sources"])
    for entry in side["entries"]:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for name in side["sources"]:
            group = side["curves"].get((entry["env_id"], entry["config"], name))
            if group:
                grid = curve_grid(group)
                mean, lo, hi, _ = learning_curve(group, grid, reps, seed)
                ax.plot(grid, mean, color=colors[name], label=f"{name} (n={len(group)})", linewidth=1.8)
                ax.fill_between(grid, lo, hi, color=colors[name], alpha=0.2, linewidth=0)
        ax.set_title(f"{entry['env_id']}, {entry['config']}: evaluation success rate (mean, 95% bootstrap CI)")
        ax.set(xlabel="global step", ylabel="success rate", ylim=(-0.02, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="best")
        entry["image"] = f"side_by_side_{_safe_name(entry['env_id'])}_{_safe_name(entry['config'])}.png"
        fig.savefig(os.path.join(out_dir, entry["image"]), dpi=110, bbox_inches="tight")
        plt.close(fig)


def render_side_by_side(side: Dict[str, Any], image_prefix: str = "") -> str:
    ref = side["sources"][0]
    header = ["env", "config", "code", "runs", "budget"] + [f"IQM of {v} [95% CI]" for v in SIDE_SCORES.values()]
    rows = [[e["env_id"], e["config"], name, str(r["n_runs"]), f"{e['budget']:,}", *(_fmt_est(r[k]) for k in SIDE_SCORES),
             "reference" if name == ref else {True: "agrees", False: "differs", None: "-"}[r.get("agrees")]]
            for e in side["entries"] for name, r in e["rows"].items()]
    lines = _table(header + [f"against {ref} (both CIs overlap)"], rows)
    for e in side["entries"]:
        if e["left_out"]:
            lines.append(f"- {e['env_id']} {e['config']}: left out (short of the budget): {'; '.join(e['left_out'])}")
        if e.get("image"):
            lines += ["", f"![{e['env_id']} {e['config']} side by side]({image_prefix}{e['image']})"]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- CLI


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results_dirs", nargs="+", metavar="RESULTS_DIR", help="folders searched recursively for runs")
    p.add_argument("--out", default="benchmarks/results/report", help="output folder (default: %(default)s)")
    p.add_argument("--metric", choices=("best", "last"), default="best", help="score of a run (default: %(default)s, paper protocol)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default: %(default)s)")
    p.add_argument("--readme", default=None, help="README whose results markers are replaced with the tables")
    p.add_argument(
        "--pair",
        action="append",
        default=None,
        metavar=f"'X{PAIR_SEPARATOR}Y'",
        help="probability-of-improvement pair (repeatable); default: every config vs its Baseline with the same components",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG files")
    p.add_argument("--side-by-side", nargs="+", default=None, metavar="NAME=DIR",
                   help="code bases' runs (folders with eval.csv and config.json) to compare per (env, config), the "
                   "first one the reference; writes side_by_side.md (and the README's side-by-side block)")
    return p.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    a = parse_args(argv)
    try:
        if a.readme:
            _check_readme(a.readme)  # fail before any work if the markers are missing
        sources = [tuple(x.split("=", 1)) for x in a.side_by_side or []]
        if any(len(x) != 2 or not all(x) for x in sources):
            raise ReportError(f"--side-by-side expects NAME=DIR, got {a.side_by_side}")
        pairs = [parse_pair(s) for s in a.pair] if a.pair else None
        runs, notes = load_runs(a.results_dirs)
        if not runs:
            raise ReportError(
                "no runs found: no folder with eval.csv (with evaluation rows) and args.json under "
                + ", ".join(a.results_dirs)
            )
        summary = build_summary(runs, metric=a.metric, reps=a.reps, seed=a.seed, pairs=pairs, notes=notes)
        os.makedirs(a.out, exist_ok=True)
        if not a.no_plots:
            summary["images"] = make_plots(summary, runs, a.out, a.reps, a.seed)
        with open(os.path.join(a.out, "summary.json"), "w", encoding="utf-8") as f:
            json.dump(_json_clean(summary), f, indent=2)
            f.write("\n")
        md = "# HiER results report\n\n" + render_markdown(summary, image_prefix="", level=2)
        with open(os.path.join(a.out, "report.md"), "w", encoding="utf-8") as f:
            f.write(md)
        if a.readme:
            rel = os.path.relpath(os.path.abspath(a.out), os.path.dirname(os.path.abspath(a.readme)))
            prefix = "" if rel == "." else rel.replace(os.sep, "/") + "/"
            update_readme(a.readme, render_markdown(summary, image_prefix=prefix, level=3))
        if sources:
            side = side_by_side(sources, a.reps, a.seed)
            if not a.no_plots:
                plot_side_by_side(side, a.out, a.reps, a.seed)
            with open(os.path.join(a.out, "side_by_side.json"), "w", encoding="utf-8") as f:
                json.dump(_json_clean({k: v for k, v in side.items() if k != "curves"}), f, indent=2)
            with open(os.path.join(a.out, "side_by_side.md"), "w", encoding="utf-8") as f:
                f.write(render_side_by_side(side))
            if a.readme:
                with open(a.readme, encoding="utf-8", newline="") as f:
                    text = replace_between_markers(f.read(), render_side_by_side(side, prefix), SIDE_START, SIDE_END)
                with open(a.readme, "w", encoding="utf-8", newline="") as f:
                    f.write(text)
    except ReportError as exc:
        print(f"report.py: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"report: {summary['n_runs']} runs, {len(summary['envs_order'])} envs, {len(summary['configs_order'])} configs"
        f" -> {os.path.join(a.out, 'report.md')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
