"""The authors' replay path on scripted episodes of one env: their task env (GymPanda, GymFetch or GymMaze, built
as env_trajectories.authors_task does), their HER (final, k = 4, state check) and their ReplayBuffer, stored as
their runner does (real transitions, then HER if the episode was truncated). Run in their venv, from their code:

    cd <dest>/code && PYTHONPATH=. <dest>/venv/bin/python <repo>/benchmarks/authors_checks/replay_authors.py \
        ENV authors.pkl

ENV: PandaPush (PandaPush-v3), FetchPush (FetchPush-v2), FetchSlide (FetchSlide-v2, with HER final_valid as their
FetchSlide runs had it), PointMaze-Wall or PointMaze-S (PointMaze_UMaze-v3 with their maps 7x7_wall, 7x7_S). The
episodes: 60 pushes from behind the object towards the goal on PandaPush, FetchPush and FetchSlide (where some
pucks slide off the table), with Gaussian action noise growing with the reset seed; on each maze 10 walks along the
shortest path of cells to the goal cell, with noise growing likewise, and 10 of uniform random actions. Some succeed
(terminated, not relabelled), the others are relabelled where the object (the point) moved. replay_ours.py replays
them through ours. The file holds the episodes, whether HER relabelled each, and the buffer's rows (``term``: their
done flag).
"""

import os
import pickle
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # env_trajectories.py, beside this file
from env_trajectories import AUTHORS_TASKS, authors_task, cells_to_goal, push, walk  # noqa: E402
from rltrain.algos.her.HER import HER  # noqa: E402
from rltrain.buffers.replay import ReplayBuffer  # noqa: E402

EPISODES = {"PandaPush": 60, "FetchPush": 60, "FetchSlide": 60, "PointMaze-Wall": 20, "PointMaze-S": 20}
STRATEGY = {"FetchSlide": "final_valid"}  # HER's goal selection; "final" elsewhere


def action(name: str, o: np.ndarray, t: int, seed: int, rng, maze, steps) -> np.ndarray:
    """The scripted action of episode ``seed`` at step t."""
    if name == "PandaPush":  # observation: end effector 0:3, object 6:9
        return push(o, t, slice(0, 3), slice(6, 9), rng.normal(0, 0.3 + 0.02 * seed, 3))
    if name.startswith("Fetch"):  # observation: gripper 0:3, object 3:6
        return push(o, t, slice(0, 3), slice(3, 6), rng.normal(0, 0.3 + 0.02 * seed, 4))
    if seed < EPISODES[name] // 2:
        return walk(o, maze, steps, rng.normal(0, 0.2 + 0.1 * seed, 2))
    return rng.uniform(-1, 1, 2)  # the other half of the maze episodes wanders, as a policy early in training does


def main(name: str, out_path: str) -> None:
    task = authors_task(*AUTHORS_TASKS[name])
    strategy = STRATEGY.get(name, "final")
    task.config["buffer"]["her"] = {"goal_selection_strategy": strategy, "n_sampled_goal": 4, "state_check": True}
    u, horizon = task.env.unwrapped, task.max_ep_len
    space = task.env.observation_space
    obs_dim = space["observation"].shape[0] + space["desired_goal"].shape[0]
    buf = ReplayBuffer(obs_dim, task.env.action_space.shape[0], 200_000)
    her = HER(task.config, task.config_framework, task, buf)
    episodes, relabelled = [], []
    for seed in range(EPISODES[name]):
        od, _ = task.env.reset(seed=seed)
        o = np.concatenate((od["observation"], od["desired_goal"]))  # what every task env of theirs stores
        rng, ep, raw = np.random.default_rng(1000 + seed), [], []
        steps = cells_to_goal(u.maze, od["desired_goal"]) if name.startswith("PointMaze") else None
        while True:
            a = action(name, o, len(ep), seed, rng, getattr(u, "maze", None), steps).astype(np.float32)
            o2, r, terminated, truncated, _ = task.step(a)
            o2d = task.env.last[0]
            ep.append((o, a, r, o2, False if len(ep) + 1 == horizon else terminated or truncated))  # as their runner
            raw.append(dict(obs=od["observation"], ag=od["achieved_goal"], dg=od["desired_goal"], a=a, r=r,
                            obs2=o2d["observation"], ag2=o2d["achieved_goal"], term=terminated, trunc=truncated))
            o, od = o2, o2d
            if terminated or truncated:
                break
        for transition in ep:
            buf.store(*transition)
        relabelled.append(bool(truncated and her.add_virtial_experience(ep)))
        episodes.append(raw)
    n = buf.size
    with open(out_path, "wb") as f:
        pickle.dump(dict(env=name, task=" ".join(x for x in AUTHORS_TASKS[name] if x), strategy=strategy,
                         episodes=episodes, relabelled=relabelled, obs=buf.obs_buf[:n], act=buf.act_buf[:n],
                         rew=buf.rew_buf[:n], next_obs=buf.obs2_buf[:n], term=buf.done_buf[:n]), f)
    successes = sum(e[-1]["term"] for e in episodes)
    print(f"{name}: {len(episodes)} episodes, {successes} successes, {sum(relabelled)} relabelled, {n} rows")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in EPISODES:
        sys.exit(f"usage: replay_authors.py ENV OUT.pkl; ENV one of {', '.join(EPISODES)}")
    main(*sys.argv[1:])
