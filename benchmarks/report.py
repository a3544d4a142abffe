"""Results report for HiER / HiER+ / E2H-ISE runs: the paper's protocol, rliable's statistics.

    python benchmarks/report.py RESULTS_DIR [...] --out benchmarks/results/report [--metric best|last] [--reps 2000]
        [--seed 0] [--readme README.md [docs/fidelity.md ...]] [--pair "X vs Y" ...] [--no-plots]
        [--side-by-side NAME=DIR ... [--side-pair "X > Y" ...] [--side-block NAME]]

What it reads, scores and writes: docs/reproducing.md#the-report.
"""

import argparse
import contextlib
import functools
import itertools
import json
import math
import os
import pathlib
import re
import sys
import warnings

import numpy as np
import pandas as pd
import seaborn as sns
from matplotlib import pyplot as plt
from rliable import library, metrics, plot_utils
from scipy import stats

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import labels  # noqa: E402

plt.switch_backend("Agg")

START_MARKER, END_MARKER = "<!-- results:start -->", "<!-- results:end -->"
SIDE_START, SIDE_END = "<!-- side-by-side:start -->", "<!-- side-by-side:end -->"
BLOCKS = {"results": (START_MARKER, END_MARKER), "side-by-side": (SIDE_START, SIDE_END)}  # --readme's blocks
METRICS = {"iqm": "IQM", "mean": "Mean", "median": "Median", "og": "OG"}
CI = ("", "_lo", "_hi")  # the columns of an estimate x: x, x_lo, x_hi (point, 95% CI)
SIDE_SCORES = {"best": "best success", "auc": "mean success over the evaluations (AUC)"}
SIDE_SHORT = {"best": "best", "auc": "AUC"}  # SIDE_SCORES in a column name
PAPER = pd.read_csv(os.path.join(HERE, "paper_results.csv"), comment="#")
PAPER_STEPS, PAPER_SEEDS = 500_000, 10
F3 = "{:.3f}".format


class ReportError(Exception):
    """A problem with the inputs: the CLI ends with this message."""


# ----------------------------------------------------------------------------- runs


def load_runs(roots, need="args.json"):
    """(evals, notes): a row per complete evaluation of each folder below ``roots`` with eval.csv and ``need``."""
    for root in [r for r in roots if not os.path.isdir(r)]:
        raise ReportError(f"results directory does not exist: {root}")
    found = {os.path.normpath(d) for root in roots for d, _, files in os.walk(root) if {"eval.csv", need} <= set(files)}
    frames, notes = [], []
    for d in sorted(found):
        args = {}
        try:
            for name in ("config.json", "args.json"):  # args.json wins; config.json adds run.py's label
                if os.path.exists(os.path.join(d, name)):
                    with open(os.path.join(d, name), encoding="utf-8") as f:
                        args.update(json.load(f))
            ev = pd.read_csv(os.path.join(d, "eval.csv"))
        except ValueError as exc:  # JSON, CSV or UTF-8
            notes.append(f"skipped `{d}`: unreadable ({exc})")
            continue
        if not {"global_step", "success_rate"} <= set(ev.columns):
            raise ReportError(f"{d}/eval.csv: expected a header with global_step,success_rate,mean_return,mean_length")
        ev = ev.reindex(columns=["global_step", "success_rate", "mean_return"]).apply(pd.to_numeric, errors="coerce")
        ev = ev.dropna(subset=["global_step", "success_rate"])
        if ev.empty:
            notes.append(f"skipped `{d}`: eval.csv has no evaluation rows yet")
            continue
        ev["run"], ev["env_id"], ev["config"] = d, str(args.get("env_id", "unknown-env")), labels.run_label(args)
        ev["seed"] = pd.to_numeric(args.get("seed"), errors="coerce")
        ev["finished"] = os.path.isfile(os.path.join(d, "summary.json"))
        frames.append(ev)
    if not frames:
        return pd.DataFrame(columns=["run", "env_id", "config", "seed", "global_step", "success_rate"]), notes
    evals = pd.concat(frames).astype({"seed": "Int64", "global_step": "int64"})
    return evals.sort_values(["run", "global_step"], ignore_index=True), notes


def per_run(evals):
    """One row per run, by env, config and seed: its best, last and mean (AUC) success, last return, steps."""
    g = evals.groupby("run")
    runs = g[["env_id", "config", "seed", "finished"]].first()
    runs["n_evals"], runs["last_step"], runs["last_return"] = g.size(), g.global_step.max(), g.mean_return.last()
    runs["best"], runs["last"], runs["auc"] = g.success_rate.max(), g.success_rate.last(), g.success_rate.mean()
    return runs.reset_index().sort_values(["env_id", "config", "seed", "run"], ignore_index=True)


def at_matched_budget(evals, by, among=None):
    """Evaluations up to the largest step a run of each ``by`` group (of those in ``among``, if given) reached, less
    shorter runs; the step; those."""
    last, reached = evals.groupby("run").global_step.max(), evals.groupby(by).global_step.max()
    budget = int(reached.min() if among is None else reached[reached.index.isin(among)].min())
    short = sorted(last.index[last < budget])
    return evals[(evals.global_step <= budget) & ~evals.run.isin(short)], budget, short


# ----------------------------------------------------------------------------- statistics


@contextlib.contextmanager
def seeded_global_rng(seed):
    """rliable's bootstraps draw from np.random's global state whatever random_state says: seed it, restore it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def intervals(scores, func, reps, seed):
    """{key: (3 x k) array: point, CI low, CI high of func(scores[key])}, one seeded rliable bootstrap per key."""
    out = {}
    for key, x in scores.items():
        with seeded_global_rng(seed):
            point, ci = library.get_interval_estimates({key: x}, func, reps=reps, method="percentile")
        out[key] = np.vstack([np.atleast_1d(point[key]), np.reshape(ci[key], (2, -1))])
    return out


def estimates(est, keys=METRICS):
    """{key: point, key_lo: low, key_hi: high} from an intervals() entry."""
    return {k + s: float(est[i, j]) for j, k in enumerate(keys) for i, s in enumerate(CI)}


def _metric_fn(median):
    og = metrics.aggregate_optimality_gap
    return lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x), median(x), og(x, 1.0)])


per_env_metrics = _metric_fn(np.median)  # (runs x 1): the median over runs, as in the paper's per-task tables
aggregate_metrics = _metric_fn(metrics.aggregate_median)  # (runs x envs): rliable's median of per-env means


def score_table(runs, metric, reps, seed):
    """Per-config statistics of the runs of one env (per_run rows), in the paper's config order."""
    g = runs.groupby("config")
    est = intervals({c: x[metric].to_numpy()[:, None] for c, x in g}, per_env_metrics, reps, seed)
    t = pd.DataFrame({c: estimates(e) for c, e in est.items()}).T
    t["n_runs"], t["budget"], t["seeds"] = g.size(), g.last_step.max(), g.seed.agg(list)
    t["n_unfinished"] = g.size() - g.finished.sum()
    t["n_short"] = (runs.n_evals < g.n_evals.transform("max")).groupby(runs.config).sum()
    t["max"], t["std"] = g[metric].max(), g[metric].std(ddof=0)
    t["last_success"], t["last_return"] = g["last"].mean(), g.last_return.mean()
    return t.loc[sorted(t.index, key=labels.sort_key)]


def score_matrix(runs, metric, envs):
    """(runs x envs) scores, each env cut to the smallest run count (runs by seed); and that count."""
    runs = runs[runs.env_id.isin(envs)]
    n = int(runs.groupby("env_id").size().min())
    runs = runs.groupby("env_id").head(n)
    mat = runs.assign(i=runs.groupby("env_id").cumcount()).pivot(index="i", columns="env_id", values=metric)
    return mat[list(envs)].to_numpy(dtype=float), n


def learning_curve(evals, grid, reps, seed, column="success_rate"):
    """Mean ``column`` of the runs on ``grid`` with 95% bootstrap CIs; a run counts only between its evaluations."""
    mat = np.full((evals.run.nunique(), grid.size), np.nan)
    for i, (_, ev) in enumerate(evals.groupby("run")):
        inside = (grid >= ev.global_step.min()) & (grid <= ev.global_step.max())
        mat[i, inside] = np.interp(grid[inside], ev.global_step, ev[column])
    avail, est = ~np.isnan(mat), np.full((3, grid.size), np.nan)
    for rows in {tuple(col) for col in avail.T if col.any()}:
        cols = (avail.T == rows).all(axis=1)
        sub = mat[np.array(rows)][:, cols]
        est[:, cols] = intervals({0: sub[:, None, :]}, lambda x: x[:, 0].mean(axis=0), reps, seed)[0]
    return pd.DataFrame({"step": grid, "mean": est[0], "lo": est[1], "hi": est[2], "n": avail.sum(axis=0)})


def curve_grid(evals, max_points=200):
    steps = np.unique(evals.global_step.to_numpy(dtype=float))
    return np.linspace(steps[0], steps[-1], max_points) if steps.size > max_points else steps


# ----------------------------------------------------------------------------- against the paper


def _overlap(a, b, key="iqm"):
    return bool(a[f"{key}_lo"] <= b[f"{key}_hi"] and b[f"{key}_lo"] <= a[f"{key}_hi"])


def _pair_text(p):
    hi, lo = (p.a, p.b) if p.paper_order >= 0 else (p.b, p.a)
    text = f"{hi} > {lo}: {p.verdict}" if p.paper_order else f"{hi} = {lo}: paper tie"
    if not (p.paper_order or p.tie_within_ci or p.one_run):
        text += ", ours resolved " + (f"{p.a} > {p.b}" if p.our_order > 0 else f"{p.b} > {p.a}")
    return text + (" (tie within CI)" if p.tie_within_ci else " (one run: not resolved)" if p.one_run else "")


def _span(values, fmt=str):
    return fmt(min(values)) + (f"-{fmt(max(values))}" if min(values) != max(values) else "")


def paper_comparison(table, env, metric, budget=None):
    """Our IQMs of one env (a score_table) next to the paper's: ranks and pairwise orders, per base agent."""
    paper = PAPER[PAPER.task == env].set_index("config")
    rows = table[["n_runs", "budget", "iqm", "iqm_lo", "iqm_hi"]].copy()
    rows["paper_iqm"], rows["paper_table"] = paper.iqm.reindex(rows.index), paper.table.reindex(rows.index)
    inside = (rows.iqm_lo <= rows.paper_iqm) & (rows.paper_iqm <= rows.iqm_hi)
    rows["paper_inside_ci"] = inside.astype(object).where(rows.paper_iqm.notna(), None)
    rows["agent"] = [labels.split_label(c)[0] for c in rows.index]
    shared = rows[rows.paper_iqm.notna()].groupby("agent", sort=False)
    rows["our_rank"] = shared.iqm.rank(method="min", ascending=False)
    rows["paper_rank"] = shared.paper_iqm.rank(method="min", ascending=False)
    pairs = []
    for _, g in shared:
        for a, b in itertools.combinations(g.index, 2):
            po, oo = np.sign(g.paper_iqm[a] - g.paper_iqm[b]), np.sign(g.iqm[a] - g.iqm[b])
            verdict = "paper tie" if po == 0 else "agrees" if po == oo else "disagrees"
            one_run = bool(min(g.n_runs[a], g.n_runs[b]) < 2)
            pairs.append((a, b, int(po), int(oo), verdict, _overlap(g.loc[a], g.loc[b]), one_run))
    pairs = pd.DataFrame(pairs, columns=["a", "b", "paper_order", "our_order", "verdict", "tie_within_ci", "one_run"])
    n = pairs.verdict.value_counts()
    n_tie, n_one = pairs.tie_within_ci.sum(), (pairs.one_run & ~pairs.tie_within_ci).sum()
    at = f" at the matched budget of {budget:,} steps" if budget else ""
    if paper.empty:
        sentence = f"The paper reports no numbers for {env}: no ordering to check."
    elif pairs.empty:
        sentence = f"On {env} fewer than two of our configs (of one agent) have a paper number: no ordering to check."
    else:
        sentence = (f"On {env}{at}, our IQM order of the {len(pairs)} pair(s) of configs we share with the paper:"
                    f" {n.get('agrees', 0)} agree, {n.get('disagrees', 0)} disagree, {n.get('paper tie', 0)} tied in"
                    f" the paper; {n_tie} within our 95% CIs and {n_one} more on one run of a config (not resolved by"
                    f" our seeds): {'; '.join(_pair_text(p) for p in pairs.itertuples())}.")
    b, s = rows.budget.tolist(), rows.n_runs.tolist()
    caveat = (f"Caveat: our budget is {_span(b, '{:,}'.format)} steps ({_span(b, lambda x: f'{x / PAPER_STEPS:.1%}')}"
              f" of the paper's {PAPER_STEPS:,}) and our seeds are {_span(s)} per config (the paper's: {PAPER_SEEDS});"
              " the paper's numbers are at its full budget, so orderings seen with less need not hold there.")
    if min(b) == max(b) == PAPER_STEPS and min(s) >= PAPER_SEEDS:
        caveat = f"Caveat: our budget ({PAPER_STEPS:,} steps) and seeds ({_span(s)}) match the paper's."
    if metric != "best":
        caveat += f" Our score here is the {metric} evaluation success rate, the paper's the best."
    paper_env = None if paper.empty else paper.paper_task.iloc[0]
    return dict(budget=budget, paper_env=paper_env, rows=rows, pairs=pairs, sentence=sentence, caveat=caveat)


# ----------------------------------------------------------------------------- the summary


def build_summary(evals, metric="best", reps=2000, seed=0, pairs=None, notes=()):
    """Every table of the report (DataFrames inside; write_json() writes it as JSON)."""
    if metric not in ("best", "last") or reps < 1 or evals.empty:
        raise ReportError(f"need runs, --metric best or last and --reps > 0 (got {metric!r}, {reps})")
    notes, runs = list(notes), per_run(evals)
    envs, configs = sorted(runs.env_id.unique()), sorted(runs.config.unique(), key=labels.sort_key)
    tables, matched, paper, at_budget = {}, {}, {}, []
    for env in envs:
        ev, er = evals[evals.env_id == env], runs[runs.env_id == env]
        tables[env] = score_table(er, metric, reps, seed)
        dup = er[er.seed.notna() & er.duplicated(["config", "seed"], keep=False)]
        notes += [f"{env} / {c}: duplicate seeds {sorted(set(g.seed.astype(int)))}" for c, g in dup.groupby("config")]
        why = {}  # run: what the notes say of it (one line per run)
        for r, n in zip(er.itertuples(), er.groupby("config").n_evals.transform("max")):  # n: its config's longest
            what = {"no summary.json": not r.finished, f"{r.n_evals}/{n} evaluations": r.n_evals < n}
            if any(what.values()):
                why[r.run] = [f"unfinished ({', '.join(w for w, bad in what.items() if bad)})"]
        # the configs the paper reports set the budget: an extra config (an ablation) under way must not cut them
        with_paper = sorted(set(er.config) & set(PAPER.config[PAPER.task == env]))
        among = with_paper if 0 < len(with_paper) < er.config.nunique() else None
        cut, budget, short = at_matched_budget(ev, "config", among)
        at_budget.append(per_run(cut))
        table = tables[env]
        if (er.last_step != budget).any():
            table = score_table(at_budget[-1], metric, reps, seed)
            matched[env] = {"budget": budget, "table": table, "set_by": among, "left_out": []}  # left out: short runs
            for r in er[er.run.isin(short)].itertuples():
                left_out = f"left out of the matched-budget table ({r.last_step:,} of {budget:,} steps)"
                why.setdefault(r.run, []).append(left_out)
                matched[env]["left_out"].append(f"{r.config} seed {r.seed} ({r.last_step:,} steps)")
        for r in er[er.run.isin(list(why))].itertuples():
            notes.append(f"{env} / {r.config} seed {r.seed}: {'; '.join(why[r.run])} - `{r.run}`")
        paper[env] = paper_comparison(table, env, metric, matched[env]["budget"] if env in matched else None)

    scores, aggregate, unequal = {}, {}, {}
    matched_runs = pd.concat(at_budget, ignore_index=True)  # each env at its matched budget, not early runs
    env_sets = {c: sorted(g.env_id.unique()) for c, g in matched_runs.groupby("config")}
    # configs are aggregated on one set of envs: the widest a config has (the first such in the paper's order)
    common = max((env_sets[c] for c in configs if c in env_sets), key=len)
    for c in configs:
        if c not in env_sets:
            notes.append(f"aggregate / {c}: no run at the matched budget of any env yet; left out")
            continue
        if env_sets[c] != common:
            notes.append(f"aggregate / {c}: runs at the matched budget on {', '.join(env_sets[c])} only, not on all"
                         f" of {', '.join(common)}; left out")
            continue
        cr = matched_runs[matched_runs.config == c]
        scores[c], n = score_matrix(cr, metric, common)
        last = score_matrix(cr, "last", common)[0].mean()  # over the runs the scores use
        aggregate[c] = {"envs": common, "n_envs": len(common), "runs_per_env": n, "last_success": last}
        if (cr.groupby("env_id").size() != n).any():
            unequal.setdefault(n, []).append(c)
    for n, cs in unequal.items():
        notes.append(f"aggregate / {', '.join(cs)}: unequal run counts across envs, the first {n} runs (by seed) of"
                     " each are used")
    for c, est in intervals(scores, aggregate_metrics, reps, seed).items():
        aggregate[c].update(estimates(est))
    aggregate = pd.DataFrame(aggregate).T

    poi = []
    for x, y in labels.default_pairs(configs) if pairs is None else pairs:
        common = sorted(set(runs.env_id[runs.config == x]) & set(runs.env_id[runs.config == y]))
        if not common:
            missing = ", ".join(c for c in (x, y) if c not in configs)
            notes.append(f"P(improvement) {x} vs {y}: " + (f"no runs for {missing}" if missing else "no env in common"))
            continue
        # per env, both configs at their matched budget: an unfinished config is not set against finished runs
        pair = evals[evals.config.isin([x, y]) & evals.env_id.isin(common)].groupby("env_id")
        cuts = [at_matched_budget(ev, "config") for _, ev in pair]
        pr = per_run(pd.concat([cut for cut, _, _ in cuts]))
        (mx, nx), (my, ny) = (score_matrix(pr[pr.config == c], metric, common) for c in (x, y))
        est = intervals({0: [mx, my]}, metrics.probability_of_improvement, reps, seed)[0]
        budgets = [budget for _, budget, _ in cuts]
        poi.append({"x": x, "y": y, "envs": common, "budgets": budgets, "runs_x": nx, "runs_y": ny,
                    **estimates(est, ["p"])})

    tau = np.linspace(0.0, 1.0, 101)
    with seeded_global_rng(seed):
        prof, ci = library.create_performance_profile(scores, tau, reps=reps)
    profile = {"tau": tau, **{c: {"point": prof[c], "lo": ci[c][0], "hi": ci[c][1]} for c in scores}}
    protocol = {"metric": metric, "reps": reps, "seed": seed, "ci": "95%, stratified bootstrap, percentile"}
    return dict(protocol=protocol, envs_order=envs, configs_order=configs, envs=tables, matched=matched,
                aggregate=aggregate, probability_of_improvement=poi, performance_profile=profile,
                paper_comparison=paper, notes=notes)


# ----------------------------------------------------------------------------- plots


def _save(fig, path):
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _legend(ax, n):
    ax.legend(fontsize="small", **({"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)} if n > 6 else {}))


def curves_on(ax, evals, by, order, reps, seed, column="success_rate", ylabel="success rate"):
    """Mean ``column`` of the evals of each ``by`` value (in ``order``) with 95% CIs, on one grid, into ``ax``."""
    groups = dict(tuple(evals.dropna(subset=[column]).groupby(by)))
    groups = {k: groups[k] for k in order if k in groups}
    grid = curve_grid(evals)
    curves = {f"{k} (n={ev.run.nunique()})": learning_curve(ev, grid, reps, seed, column) for k, ev in groups.items()}
    mean, ci = {k: c["mean"] for k, c in curves.items()}, {k: (c.lo, c.hi) for k, c in curves.items()}
    kw = {"xlabel": "global step", "ylabel": ylabel, "labelsize": "medium", "ticklabelsize": "medium"}
    plot_utils.plot_sample_efficiency_curve(grid, mean, ci, ax=ax, marker="", linewidth=1.8, **kw)
    _legend(ax, len(curves))


def plot_curves(evals, by, order, title, path, reps, seed):
    """Learning curves of the evals of each ``by`` value (in ``order``) with 95% CIs, on one grid."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    curves_on(ax, evals, by, order, reps, seed)
    ax.set(title=title, ylim=(-0.02, 1.02))
    _save(fig, path)


def make_plots(summary, evals, out):
    reps, seed, configs = summary["protocol"]["reps"], summary["protocol"]["seed"], summary["configs_order"]
    for env in summary["envs_order"]:
        title = f"{env}: evaluation success rate (mean, 95% bootstrap CI)"
        path = os.path.join(out, f"curves_{_safe_name(env)}.png")
        plot_curves(evals[evals.env_id == env], "config", configs, title, path, reps, seed)
    colors = dict(zip(configs, sns.color_palette("colorblind" if len(configs) <= 10 else "tab20", len(configs))))
    agg = summary["aggregate"]
    shown = list(agg.index)  # the configs with runs at a matched budget
    point = {c: agg.loc[c, list(METRICS)].to_numpy(float) for c in shown}
    ci = {c: np.array([agg.loc[c, [k + s for k in METRICS]].to_numpy(float) for s in ("_lo", "_hi")]) for c in shown}
    bottom = plt.rcParams["figure.subplot.bottom"] - 0.8 / (0.55 * len(shown))  # the x label 0.8 inch below
    kw = {"xlabel": f"success rate ({summary['protocol']['metric']} of each run)", "xlabel_y_coordinate": bottom}
    kw.update(row_height=0.55)
    fig, _ = plot_utils.plot_interval_estimates(point, ci, list(METRICS.values()), shown, colors, **kw)
    _save(fig, os.path.join(out, "aggregate_intervals.png"))
    prof = summary["performance_profile"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    profiles, cis = {c: prof[c]["point"] for c in shown}, {c: (prof[c]["lo"], prof[c]["hi"]) for c in shown}
    axes = {"xlabel": r"success rate ($\tau$)", "ylabel": r"fraction of runs with score $> \tau$"}
    plot_utils.plot_performance_profiles(profiles, prof["tau"], cis, colors=colors, ax=ax, **axes)
    _legend(ax, len(shown))
    _save(fig, os.path.join(out, "performance_profile.png"))
    poi = summary["probability_of_improvement"]
    if poi:  # pairs keyed "X<US>Y": the unit separator is in no label
        fig, ax = plt.subplots(figsize=(5, 0.6 * len(poi) + 1.2))
        est = {f"{p['x']}\x1f{p['y']}": p["p"] for p in poi}
        ci = {f"{p['x']}\x1f{p['y']}": np.array([p["p_lo"], p["p_hi"]]) for p in poi}
        plot_utils.plot_probability_of_improvement(est, ci, pair_separator="\x1f", ax=ax, xticks=[0, 0.5, 1])
        _save(fig, os.path.join(out, "probability_of_improvement.png"))


# ----------------------------------------------------------------------------- markdown and JSON


def _safe_name(text):
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text.replace("+", "plus")).strip("_") or "env"  # HiER+ is not HiER


def md_table(df):
    """A DataFrame as the lines of a markdown table: its columns as the header, every cell as text."""
    rows = [list(df.columns), ["---"] * df.shape[1], *df.astype(str).values.tolist()]
    return ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]


def _est(t, k):
    """'point [low, high]' of estimate ``k`` in every row of ``t`` (a DataFrame, or a dict: one row)."""
    rows = zip(*(np.atleast_1d(t[k + s]) for s in CI))
    return [f"{p:.3f} [{lo:.3f}, {hi:.3f}]" for p, lo, hi in rows]


def _stat_columns(t, what):
    return {f"{name} ({what})": _est(t, k) for k, name in METRICS.items()}


def _seeds(n, unfinished, short):
    flags = ", ".join(f"{k} {what}" for k, what in ((unfinished, "unfinished"), (short, "short")) if k)
    return f"{n} ({flags})" if flags else str(n)


def _run_columns(t):
    """Config, seeds (with the unfinished and short runs) and budget of a score table's rows."""
    seeds = list(map(_seeds, t.n_runs, t.n_unfinished, t.n_short))
    return {"Config": t.index, "Seeds": seeds, "Budget": t.budget.map("{:,}".format)}


def _poi_columns(poi):
    runs = poi.runs_x.astype(str) + " / " + poi.runs_y.astype(str)
    return {"X": poi.x, "Y": poi.y, "Envs": poi.envs.map(len), "Runs/env X / Y": runs}


def _env_table(t, what):
    cols = {**_run_columns(t), **_stat_columns(t, what)}
    cols.update({"Max": t["max"].map(F3), "Std": t["std"].map(F3), "Last success": t.last_success.map(F3)})
    cols["Last return"] = t.last_return.map("{:.2f}".format)
    return md_table(pd.DataFrame(cols))


def render_markdown(summary, image_prefix=None):
    """The report as markdown; with image links (``image_prefix`` + file name) unless ``image_prefix`` is None."""
    h, what, proto = "##", summary["protocol"]["metric"], summary["protocol"]
    image = functools.partial(_image, image_prefix)
    out = [
        f"Score of a run: its **{what}** evaluation success rate{' (paper protocol)' if what == 'best' else ''}."
        f" Point estimates with 95% stratified-bootstrap CIs (rliable, {proto['reps']} reps, seed {proto['seed']})."
        " OG = optimality gap to a success rate of 1.0 (lower is better). Last success / last return: mean over runs"
        " of the final evaluation. Std is over runs (ddof=0). Unfinished runs have no summary.json; short runs have"
        " fewer evaluations than the longest run of their config.",
        "",
    ]
    for env in summary["envs_order"]:
        out += [f"{h} {env}", "", *_env_table(summary["envs"][env], what)]
        m = summary["matched"].get(env)
        if m:
            cut = f"later evaluations and {len(m['left_out'])} shorter run(s) left out"
            out += ["", f"At the matched budget of {m['budget']:,} steps (the largest step that a run of every config"]
            out[-1] += f" of {env}{' that the paper reports' if m['set_by'] else ''} has reached; {cut}):"
            out += ["", *_env_table(m["table"], what)]
        out += [*image(f"{env} learning curves", f"curves_{_safe_name(env)}.png"), ""]

    agg = summary["aggregate"]
    cols = {"Config": agg.index, "Envs": agg.n_envs, "Runs/env": agg.runs_per_env, **_stat_columns(agg, what)}
    text = "rliable aggregates over the runs of a config at each env's matched budget, on one set of envs (the widest"
    text += " a config has; configs not run on all of it are left out; median = median of per-env means); runs/env:"
    out += [f"{h} Aggregate across envs", "", text + " the runs used per env (the smallest count of the config).", ""]
    out += md_table(pd.DataFrame({**cols, "Last success": agg.last_success.map(F3)}))
    out += image("aggregate metrics", "aggregate_intervals.png")
    out += image("performance profile", "performance_profile.png")
    out += ["", f"{h} Probability of improvement", ""]
    poi = pd.DataFrame(summary["probability_of_improvement"])
    if poi.empty:
        out.append("No pairs to compare (no Baseline with the same components, or no common env).")
    else:
        cols = {**_poi_columns(poi), "Budget": poi.budgets.map(lambda b: _span(b, "{:,}".format))}
        cols["P(X > Y) [95% CI]"] = _est(poi, "p")
        out += ["Each pair is scored per env at its matched budget: the largest step that a run of both configs has"
                " reached (shorter runs left out).", ""]
        out += md_table(pd.DataFrame(cols)) + image("probability of improvement", "probability_of_improvement.png")

    out += ["", f"{h} Against the paper", ""]
    out.append(
        f"Our IQM of each run's {what} evaluation success rate next to the paper's (Horváth et al., IEEE Access 2024,"
        f" Tables 4, 6, 7 and 9: IQM of the best success rate of {PAPER_SEEDS} runs at {PAPER_STEPS:,} steps). Ranks"
        " (1 = highest IQM) and pairwise orders are among the configs of an env that both we and the paper have, per"
        " base agent. A pair agrees when our IQM point estimates are in the paper's order; tie within CI: our two 95%"
        " CIs overlap. Paper inside our CI: the paper's IQM lies in our 95% CI (not tested on one run). Where the runs"
        " of an env reached different budgets, they are scored at the matched budget."
    )
    for env in summary["envs_order"]:
        pc = summary["paper_comparison"][env]
        r = pc["rows"]
        out += ["", f"{h}# {env}", ""]
        if pc["paper_env"] not in (None, env):
            out += [f"Note: the paper ran {pc['paper_env']}; we run {env} (the same task, current version).", ""]
        paper = [f"{x:.2f} ({t})" if x == x else "-" for x, t in zip(r.paper_iqm, r.paper_table)]
        cols = {"Config": r.index, "Seeds": r.n_runs, "Budget": r.budget.map("{:,}".format)}
        cols.update({f"IQM ({what}) [95% CI]": _est(r, "iqm"), "Paper IQM (best, 5e5 steps)": paper})
        cols["Paper inside our CI"] = list(map(_inside, r.paper_inside_ci, r.n_runs))
        for name, c in (("Our rank", "our_rank"), ("Paper rank", "paper_rank")):
            cols[name] = r[c].map("{:.0f}".format).replace("nan", "-")
        out += [*md_table(pd.DataFrame(cols)), "", pc["sentence"], "", pc["caveat"]]
    if summary["notes"]:
        out += ["", f"{h} Notes", "", *[f"- {n}" for n in summary["notes"]]]
    return "\n".join(out).rstrip("\n") + "\n"


def render_front(summary, image_prefix=None):
    """The README's view of the report: per env the table the paper's claims rest on (matched budget, paper IQM),
    the orderings and the curves; then the probability of improvement and the aggregate figures."""
    h, what, proto = "###", summary["protocol"]["metric"], summary["protocol"]
    image = functools.partial(_image, image_prefix)
    out = [f"Score of a run: its **{what}** evaluation success rate; IQM and mean over runs with 95% stratified"
           f"-bootstrap CIs (rliable, {proto['reps']} reps, seed {proto['seed']}). Paper: IQM of {PAPER_SEEDS} runs at"
           f" {PAPER_STEPS:,} steps (Tables 4, 6, 7, 9). Paper inside our CI: the paper's IQM lies in our 95% CI"
           " (a config with one run has no CI: \"one run\").", ""]
    for env in summary["envs_order"]:
        m, pc = summary["matched"].get(env), summary["paper_comparison"][env]
        t, r = (m["table"] if m else summary["envs"][env]), pc["rows"]
        cols = {**_run_columns(t), f"IQM ({what}) [95% CI]": _est(t, "iqm"), f"Mean ({what})": _est(t, "mean")}
        cols["Last success"] = t.last_success.map(F3)
        cols["Paper IQM"] = [f"{x:.2f}" if x == x else "-" for x in r.paper_iqm]
        cols["Paper inside our CI"] = list(map(_inside, r.paper_inside_ci, r.n_runs))
        out += [f"{h} {env}", "", *md_table(pd.DataFrame(cols)), "", pc["sentence"]]
        if m and m["left_out"]:
            out += ["", f"Under way or short, left out at {m['budget']:,} steps: {'; '.join(m['left_out'])}."]
        out += [*image(f"{env} learning curves", f"curves_{_safe_name(env)}.png"), ""]
    poi = pd.DataFrame(summary["probability_of_improvement"])
    out += [f"{h} Across envs", ""]
    if not poi.empty:
        cols = {**_poi_columns(poi), "P(X > Y) [95% CI]": _est(poi, "p")}
        out += ["Probability of improvement, per env at the matched budget of each pair:", ""]
        out += md_table(pd.DataFrame(cols))
    out += image("probability of improvement", "probability_of_improvement.png")
    out += image("aggregate metrics", "aggregate_intervals.png")
    notes = [n for n in summary["notes"] if n.startswith("aggregate")]
    out += ["", *[f"- {n}" for n in notes]] if notes else []
    return "\n".join(out).rstrip("\n") + "\n"


def _image(prefix, alt, name):
    """A blank line and the link to figure ``name`` (``prefix`` + name); nothing when ``prefix`` is None."""
    return [] if prefix is None else ["", f"![{alt}]({prefix}{name})"]


def _inside(inside, n_runs):
    """yes / no: the paper's IQM in our 95% CI; one run: a CI of one run is its score, no test; -: no paper IQM."""
    if inside is None:
        return "-"
    if n_runs < 2:
        return "one run"
    return "yes" if inside else "no"


def replace_between_markers(text, block, start=START_MARKER, end=END_MARKER):
    """``text`` with what lies between the markers replaced by ``block``, in the text's line endings."""
    if text.count(start) != 1 or text.count(end) != 1 or text.index(end) < text.index(start):
        raise ReportError(f"must contain one '{start}' and, after it, one '{end}' marker")
    i, j, nl = text.index(start) + len(start), text.index(end), "\r\n" if "\r\n" in text else "\n"
    return text[:i] + nl + block.replace("\r\n", "\n").strip("\n").replace("\n", nl) + nl + text[j:]


def readme_targets(paths, blocks):
    """{block: the files of ``paths`` holding its markers} for each of ``blocks`` ({name: (start, end)}), or
    ReportError before any work."""
    known = {**BLOCKS, **blocks}
    held = {b: [] for b in known}
    for path in paths:
        if not os.path.isfile(path):
            raise ReportError(f"--readme file not found: {path}")
        text = pathlib.Path(path).read_text(encoding="utf-8")
        found = [b for b, (start, end) in known.items() if start in text or end in text]
        if not found:
            raise ReportError(f"--readme {path} holds no block markers ({', '.join(s for s, _ in known.values())})")
        for b in found:
            try:
                replace_between_markers(text, "", *known[b])
            except ReportError as exc:
                raise ReportError(f"--readme {path}: {exc}") from None
            held[b].append(path)
    for b in [b for b in blocks if not held[b]]:
        raise ReportError(f"the {b} block has no file with its markers ('{known[b][0]}') among --readme "
                          + " ".join(paths))
    return {b: held[b] for b in blocks}


def image_prefix(path, out):
    """The prefix of image links to files in ``out``, relative to the Markdown file ``path``."""
    prefix = os.path.relpath(os.path.abspath(out), os.path.dirname(os.path.abspath(path))) + "/"
    return "" if prefix == "./" else prefix.replace(os.sep, "/")


def update_readme(path, block, start=START_MARKER, end=END_MARKER):
    with open(path, encoding="utf-8", newline="") as f:
        text = replace_between_markers(f.read(), block, start, end)
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(text)


def _json(obj):
    """Strict JSON: DataFrames as {row: {column: value}}, NaN and NA as null, numpy as Python values."""
    if isinstance(obj, pd.DataFrame):  # rows by label, or a list of rows
        obj = obj.to_dict("records" if isinstance(obj.index, pd.RangeIndex) else "index")
    if isinstance(obj, dict):
        return {str(k): _json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray, pd.Series)):
        return [_json(v) for v in obj]
    obj = obj.item() if isinstance(obj, np.generic) else obj
    return None if obj is pd.NA or isinstance(obj, float) and not math.isfinite(obj) else obj


def write_json(path, obj):
    with open(path, "w", encoding="utf-8") as f:
        json.dump(_json(obj), f, indent=2, allow_nan=False)


# ----------------------------------------------------------------------------- side by side with the authors' code


def side_by_side(sources, reps, seed, pairs=()):
    """Per (env, config) with runs of the reference (1st name), at matched budget, the IQMs of ``sources``
    ([(name, folder)]; a name given twice pools its folders, a folder given twice counts once) and whether they
    agree with the reference, and the tests of ``pairs`` ([(x, y)]: is x above y?); where the matched budget leaves
    runs out, a second entry (``every_run``) scores all runs up to the step each of them reached."""
    sources = dict.fromkeys((name, os.path.abspath(root)) for name, root in sources)
    names = list(dict.fromkeys(name for name, _ in sources))
    found = [load_runs([root], need="config.json")[0].assign(source=name) for name, root in sources]
    evals = pd.concat([ev for ev in found if not ev.empty])  # a source without runs yet adds none
    entries = []
    for (env, config), ev in evals.groupby(["env_id", "config"]):
        if names[0] not in set(ev.source):
            continue
        cut, budget, short = at_matched_budget(ev, "source")
        source_of, last = ev.groupby("run").source.first(), ev.groupby("run").global_step.max()
        scopes = [(cut, budget, short)] + ([at_matched_budget(ev, "run")] if short else [])  # every run: by run
        for i, (cut, budget, short) in enumerate(scopes):
            runs = per_run(cut).join(source_of, on="run")
            rows, tests = side_rows(runs, names, reps, seed), side_tests(runs, pairs, reps, seed)
            left_out = [f"{source_of[r]}: {os.path.basename(r)} (evaluated up to {last[r]:,})" for r in short]
            entries.append(dict(env_id=env, config=config, budget=budget, every_run=i > 0, rows=rows, tests=tests,
                                left_out=left_out, evals=cut))
    return {"sources": names, "entries": entries}


def side_rows(runs, names, reps, seed):
    """Per name of ``names`` with runs in ``runs`` (per_run's rows with their source): its runs, the IQMs of
    SIDE_SCORES with CIs and whether they agree with the first name's."""
    rows = {}
    for name in [n for n in names if n in set(runs.source)]:
        g = runs[runs.source == name]
        est = intervals({k: g[[k]].to_numpy() for k in SIDE_SCORES}, metrics.aggregate_iqm, reps, seed)
        rows[name] = {"n_runs": len(g), **{k + s: e[i, 0] for k, e in est.items() for i, s in enumerate(CI)}}
        short = g.run.map(lambda r: os.path.basename(r).rsplit("_", 1)[-1])  # r1, s1: the run's own number
        rows[name]["per_run"] = sorted(zip(short, g[list(SIDE_SCORES)].to_dict("records")), key=lambda x: x[0])
    ref = rows.get(names[0])
    for name, row in rows.items():
        row["agrees"] = None if ref is None or name == names[0] else all(_overlap(row, ref, k) for k in SIDE_SCORES)
    return rows


def side_tests(runs, pairs, reps, seed):
    """Per pair (x, y) of sources both in ``runs``, on each of SIDE_SCORES: P(X > Y) with its 95% CI (rliable's
    probability of improvement) and the one-sided Mann-Whitney U test's p-value of X > Y (scipy)."""
    tests = []
    for x, y in [(x, y) for x, y in pairs if {x, y} <= set(runs.source)]:
        test = {"x": x, "y": y, "n_x": int((runs.source == x).sum()), "n_y": int((runs.source == y).sum())}
        for k in SIDE_SCORES:
            a, b = (runs.loc[runs.source == s, [k]].to_numpy(float) for s in (x, y))
            est = intervals({0: [a, b]}, metrics.probability_of_improvement, reps, seed)[0]
            test.update({f"p_{k}{s}": est[i, 0] for i, s in enumerate(CI)})
            test[f"mwu_{k}"] = stats.mannwhitneyu(a[:, 0], b[:, 0], alternative="greater").pvalue
        tests.append(test)
    return tests


SCALAR_PANELS = {"hier_buffer_size": "B_hier rows", "train_success_rate": "training success rate (last 10 episodes)"}


def plot_side_by_side(side, out, reps, seed):
    """One learning-curve figure per (env, config): every source's mean success with its 95% bootstrap CI; and where
    runs have scalars.csv (benchmarks/scalars.py), one of |B_hier| and the training success rate."""
    for e in [e for e in side["entries"] if not e["every_run"]]:  # an every_run entry: the same curves, shorter
        e["image"] = f"side_by_side_{_safe_name(e['env_id'])}_{_safe_name(e['config'])}.png"
        title = f"{e['env_id']}, {e['config']}: evaluation success rate (mean, 95% bootstrap CI)"
        plot_curves(e["evals"], "source", side["sources"], title, os.path.join(out, e["image"]), reps, seed)
        files = {r: os.path.join(r, "scalars.csv") for r in e["evals"].run.unique()}
        found = [pd.read_csv(p).assign(run=r) for r, p in files.items() if os.path.isfile(p)]
        if not found:
            continue
        cut = e["evals"][["run", "source"]].drop_duplicates().merge(pd.concat(found), on="run")
        cut = cut[cut.global_step <= e["budget"]]
        e["scalars_image"] = e["image"].replace("side_by_side_", "side_by_side_scalars_")
        fig, axes = plt.subplots(1, len(SCALAR_PANELS), figsize=(13, 4.5))
        for ax, (column, ylabel) in zip(axes, SCALAR_PANELS.items()):
            curves_on(ax, cut, "source", side["sources"], reps, seed, column, ylabel)
        fig.suptitle(f"{e['env_id']}, {e['config']}: at each evaluation (mean, 95% bootstrap CI; runs with scalars)")
        _save(fig, os.path.join(out, e["scalars_image"]))


def render_side_by_side(side, image_prefix="", per_run=False):  # per_run: a line of each source's runs too
    ref, rows = side["sources"][0], []
    verdict = {True: "agrees", False: "differs", None: "-"}
    for e in side["entries"]:
        for name, r in e["rows"].items():
            cols = {"env": e["env_id"], "config": e["config"], "code": name, "runs": r["n_runs"]}
            cols["budget"] = f"{e['budget']:,}"
            cols.update({f"IQM of {v} [95% CI]": _est(r, k)[0] for k, v in SIDE_SCORES.items()})
            cols[f"against {ref} (both CIs overlap)"] = "reference" if name == ref else verdict[r["agrees"]]
            rows.append(cols)
    notes = []
    for e in side["entries"]:
        if e["left_out"]:
            notes.append(f"- {e['env_id']} {e['config']}: left out (short of the budget): {'; '.join(e['left_out'])}")
        if e["every_run"]:
            notes.append(f"- {e['env_id']} {e['config']}: the rows at {e['budget']:,} score every run, up to that step")
    lines = md_table(pd.DataFrame(rows)) + ([""] + notes if notes else [])
    tests = []
    for e in side["entries"]:
        for t in e["tests"]:
            cols = {"env": e["env_id"], "config": e["config"], "budget": f"{e['budget']:,}"}
            cols.update({"X > Y": f"{t['x']} > {t['y']}", "runs X / Y": f"{t['n_x']} / {t['n_y']}"})
            for k, v in SIDE_SCORES.items():
                cols[f"P(X > Y), {v} [95% CI]"] = _est(t, f"p_{k}")[0]
                cols[f"one-sided Mann-Whitney p, {SIDE_SHORT[k]}"] = f"{t[f'mwu_{k}']:.3f}"
            tests.append(cols)
    if tests:
        lines += ["", *md_table(pd.DataFrame(tests))]
    for e in [e for e in side["entries"] if per_run]:  # each budget of the study
        lines += ["", f"Per run, {' / '.join(SIDE_SCORES.values())}, {e['env_id']} {e['config']} at {e['budget']:,}:"]
        lines += [f"- {name}: " + ", ".join(f"{run} " + " / ".join(F3(s[k]) for k in SIDE_SCORES)
                                           for run, s in r["per_run"]) for name, r in e["rows"].items()]
    for e in side["entries"]:
        if e.get("image"):
            lines += ["", f"![{e['env_id']} {e['config']} side by side]({image_prefix}{e['image']})"]
        if e.get("scalars_image"):
            lines += ["", f"![{e['env_id']} {e['config']}: B_hier and training success]({image_prefix}"
                      f"{e['scalars_image']})"]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- command line


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results_dirs", nargs="+", metavar="RESULTS_DIR", help="folders searched for runs")
    p.add_argument("--out", default="benchmarks/results/report", help="output folder (default: %(default)s)")
    p.add_argument("--metric", choices=("best", "last"), default="best", help="score of a run (default: best)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default: %(default)s)")
    p.add_argument("--readme", nargs="+", default=[], metavar="FILE",
                   help="Markdown files whose generated blocks (results, side-by-side) are replaced between markers")
    p.add_argument("--pair", action="append", metavar="'X vs Y'", help="probability-of-improvement pair (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--side-by-side", nargs="+", default=[], metavar="NAME=DIR", help="code bases' runs, 1st: reference")
    p.add_argument("--side-pair", action="append", default=[], metavar="'X > Y'",
                   help="side by side: P(X > Y) and a one-sided Mann-Whitney test of two NAMEs (repeatable)")
    p.add_argument("--side-block", metavar="NAME", help="side by side: write the block between <!-- NAME:start/end -->"
                   " markers of the --readme files, and no results block (a study beside the main one)")
    a = p.parse_args(argv)
    try:
        sources = [tuple(x.split("=", 1)) for x in a.side_by_side]
        pairs = [tuple(x.strip() for x in text.split(" vs ")) for text in a.pair or []]
        side_pairs = [tuple(x.strip() for x in text.split(" > ")) for text in a.side_pair]
        if any(len(x) != 2 or not all(x) for x in sources + pairs + side_pairs):
            raise ReportError(f"expected --pair 'X vs Y', --side-by-side NAME=DIR and --side-pair 'X > Y', got "
                              f"{a.pair}, {a.side_by_side}, {a.side_pair}")
        unknown = {n for pair in side_pairs for n in pair} - {name for name, _ in sources}
        if unknown or (a.side_block and not sources):
            raise ReportError(f"--side-pair and --side-block need --side-by-side with each NAME they use (unknown: "
                              f"{', '.join(sorted(unknown)) or 'none'})")
        side_block = a.side_block or "side-by-side"
        side_markers = (f"<!-- {side_block}:start -->", f"<!-- {side_block}:end -->")
        blocks = {"results": BLOCKS["results"]}
        if a.side_block:  # a study of its own: its block only
            blocks = {side_block: side_markers}
        elif sources:
            blocks[side_block] = side_markers
        # fail before any work if a block this run makes has no file with its markers
        targets = readme_targets(a.readme, blocks) if a.readme else {}
        evals, notes = load_runs(a.results_dirs)
        if evals.empty:
            raise ReportError(f"no runs found: no folder with eval.csv (with rows) and args.json in {a.results_dirs}")
        summary = build_summary(evals, a.metric, a.reps, a.seed, pairs or None, notes)
        os.makedirs(a.out, exist_ok=True)
        if not a.no_plots:
            make_plots(summary, evals, a.out)
        write_json(os.path.join(a.out, "summary.json"), summary)
        report_md = "# HiER results report\n\n" + render_markdown(summary, None if a.no_plots else "")
        pathlib.Path(a.out, "report.md").write_text(report_md, encoding="utf-8")
        for path in targets.get("results", []):  # image links relative to each file
            update_readme(path, render_front(summary, None if a.no_plots else image_prefix(path, a.out)))
        if sources:
            side = side_by_side(sources, a.reps, a.seed, side_pairs)
            if not a.no_plots:
                plot_side_by_side(side, a.out, a.reps, a.seed)
            entries = [{k: v for k, v in e.items() if k != "evals"} for e in side["entries"]]
            write_json(os.path.join(a.out, "side_by_side.json"), {**side, "entries": entries})
            per_run = bool(a.side_block)  # a study's block lists its runs
            pathlib.Path(a.out, "side_by_side.md").write_text(render_side_by_side(side, "", per_run), encoding="utf-8")
            for path in targets.get(side_block, []):
                update_readme(path, render_side_by_side(side, image_prefix(path, a.out), per_run), *side_markers)
    except ReportError as exc:
        print(f"report.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"report: {evals.run.nunique()} runs, {len(summary['envs_order'])} envs -> {a.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
