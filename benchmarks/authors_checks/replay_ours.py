"""Our replay path on the episodes replay_authors.py saved: Episode, her_eligible, her_transitions, ReplayBuffer
(the sac_hier.py defaults: HER final, k = 4, only truncated episodes, min move 0.01, a success ends the episode,
reward and terminated from curriculum.goal_env_functions); compares the two buffers row by row.

    python -m benchmarks.authors_checks.replay_ours authors.pkl [more.pkl ...]   # from the repository root

Per file: which columns are identical; for the reward and the done flag, how many real and relabelled rows differ;
on relabelled rows the distribution of the authors' done values (their Fetch and PointMaze HER store the goal
distance there) and how far 1 - done, the factor of their backup r + gamma (1 - d) Q', lies from ours.
"""

import pickle
import sys

import numpy as np

import buffers
import curriculum
from benchmarks.authors_checks.env_trajectories import OUR_IDS

DONE_EDGES = (0, 0.005, 0.05, 0.45, 1, 2, 5)  # bins of the authors' relabelled done values (the goal distance)


def our_rows(name: str, episodes: list, strategy: str = "final") -> tuple:
    """Our buffer's rows for the saved episodes (HER ``strategy``), a mask of the relabelled rows, and which episodes
    were relabelled."""
    curriculum.register_paper_mazes()
    env = curriculum.make_env(OUR_IDS[name], 0, True)
    compute_reward, compute_terminated, _ = curriculum.goal_env_functions(env, True)
    first = episodes[0][0]
    obs_dim, goal_dim, act_dim = len(first["obs"]), len(first["dg"]), len(first["a"])
    buf = buffers.ReplayBuffer(200_000, obs_dim + goal_dim, act_dim)
    episode, rng = buffers.Episode(env.spec.max_episode_steps, obs_dim, goal_dim, act_dim), np.random.default_rng(0)
    relabelled, virtual = [], []
    for steps in episodes:
        episode.clear()
        for s in steps:
            episode.add(s["obs"], s["ag"], s["dg"], s["a"], s["r"], s["obs2"], s["ag2"], s["term"])
        buf.add(*episode.transitions())
        virtual += [False] * len(steps)
        relabelled.append(episode.her_eligible(steps[-1]["trunc"], True, 0.01))
        if relabelled[-1]:
            buf.add(*episode.her_transitions(strategy, 4, rng, compute_reward, compute_terminated,
                                             curriculum.off_table(env)))
            virtual += [True] * 4 * len(steps)
    n = len(buf)
    rows = {key: getattr(buf, key)[:n] for key in ("obs", "act", "rew", "next_obs", "term")}
    return rows, np.array(virtual, bool), relabelled


def done_distribution(done: np.ndarray) -> str:
    """Quartiles of the done values and their shares in the bins of DONE_EDGES."""
    q = np.quantile(done, [0, 0.25, 0.5, 0.75, 1])
    bins = [("= 0", done == 0)]
    bins += [(f"({lo:g}, {hi:g}]", (done > lo) & (done <= hi)) for lo, hi in zip(DONE_EDGES, DONE_EDGES[1:])]
    bins.append((f"> {DONE_EDGES[-1]:g}", done > DONE_EDGES[-1]))
    shares = ", ".join(f"{label} {mask.mean():.1%}" for label, mask in bins if mask.any())
    return f"min {q[0]:.4f}, quartiles {q[1]:.4f} {q[2]:.4f} {q[3]:.4f}, max {q[4]:.4f}; {shares}"


def compare(path: str) -> None:
    with open(path, "rb") as f:
        theirs = pickle.load(f)
    name = theirs.get("env", "PandaPush")  # files saved before replay_authors.py took ENV held PandaPush
    strategy = theirs.get("strategy", "final")  # files saved before FetchSlide: final
    ours, virtual, relabelled = our_rows(name, theirs["episodes"], strategy)
    successes = sum(bool(e[-1]["term"]) for e in theirs["episodes"])
    print(f"{name}: the authors' {theirs.get('task', 'PandaPush-v3')} (their task env and HER {strategy}) against our "
          f"{OUR_IDS[name]}'s rules")
    line = f"  {len(relabelled)} episodes, {successes} successes; relabelled: ours {sum(relabelled)}"
    if "relabelled" in theirs:
        same = relabelled == theirs["relabelled"]
        line += f", the authors' {sum(theirs['relabelled'])}, {'the same' if same else 'DIFFERENT'} episodes"
    print(line)
    n, n_theirs = len(ours["rew"]), len(theirs["rew"])
    if n != n_theirs:
        print(f"  rows: ours {n}, the authors' {n_theirs}: not compared row by row")
        return
    same = [key for key in ours if np.array_equal(ours[key], theirs[key])]
    print(f"  rows: {n} in both ({(~virtual).sum()} real, {virtual.sum()} relabelled); "
          f"identical: {', '.join(same) or 'none'}")
    if strategy != "final":  # how many relabelled rows the strategy moves off final's goal
        moved = (our_rows(name, theirs["episodes"], "final")[0]["obs"] != ours["obs"]).any(axis=1)
        print(f"  {strategy} against final: {moved.sum()} of {virtual.sum()} relabelled rows "
              f"({moved.sum() / max(virtual.sum(), 1):.1%}) get another goal (the object fell off the table)")
    done = theirs["term"].astype(np.float64)
    for label, mask in (("real", ~virtual), ("relabelled", virtual)):
        r_diff = mask & (ours["rew"] != theirs["rew"])
        d_diff = mask & (ours["term"] != done)
        where = ""
        if label == "relabelled" and r_diff.any():
            where = f" (their done, the goal distance, there in [{done[r_diff].min():.4f}, {done[r_diff].max():.4f}])"
        share = [x.sum() / max(mask.sum(), 1) for x in (r_diff, d_diff)]
        print(f"  {label} rows: reward differs in {r_diff.sum()} of {mask.sum()} ({share[0]:.1%}){where}; "
              f"done flag differs in {d_diff.sum()} ({share[1]:.1%})")
    if virtual.any():
        d, term = done[virtual], ours["term"][virtual]
        print(f"  the authors' done on relabelled rows: {done_distribution(d)}")
        gap = np.abs(d - term)  # = |(1 - d) - (1 - term)|, the change in the backup's bootstrap factor
        print(f"  |(1 - theirs) - (1 - ours)| on relabelled rows: mean {gap.mean():.4f}, max {gap.max():.4f}; "
              f"1 - done < 0 (the bootstrap term enters negated) in {(d > 1).sum()} rows ({(d > 1).mean():.1%})")
        print(f"  relabelled rows with reward 0: ours {int((ours['rew'][virtual] == 0).sum())}, the authors' "
              f"{int((theirs['rew'][virtual] == 0).sum())}; terminated in ours {int(term.sum())}")
        for label, rows in (("terminates (1 - d = 0)", term == 1), ("does not (1 - d = 1)", term == 0)):
            if rows.any():
                factor = 1 - d[rows]
                print(f"  where ours {label}: the authors' 1 - done in [{factor.min():.4f}, {factor.max():.4f}], "
                      f"mean {factor.mean():.4f} ({rows.sum()} rows)")


if __name__ == "__main__":
    for p in sys.argv[1:]:
        compare(p)
