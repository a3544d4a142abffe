"""Fixed-action trajectories of one env family, saved to compare two installs (or the authors' task env with ours).

    python -m benchmarks.authors_checks.env_trajectories panda ours.npz      # from the repository root
    <authors' venv>/bin/python -m benchmarks.authors_checks.env_trajectories panda authors.npz
    cd <dest>/code && PYTHONPATH=. <authors' venv>/bin/python <repo>/benchmarks/authors_checks/env_trajectories.py \
        fetch authors.npz --authors                                           # the same for maze
    python -m benchmarks.authors_checks.env_trajectories fetch ours.npz
    python -m benchmarks.authors_checks.env_trajectories fetch ours_from_v2.npz --from-state authors.npz
    python -m benchmarks.authors_checks.env_trajectories --compare authors.npz ours.npz

panda: PandaPush-v3 and PandaSlide-v3 through gym.make, the same code in both venvs. fetch: FetchPush, the authors'
v2 through their GymFetch (``--authors``, in their venv and code folder; ``--authors-id FetchPush-v4`` where their
code carries fetch_tasks.patch and gymnasium-robotics registers v4) or our v4 through curriculum.make_env. maze:
the paper's two mazes, the authors' PointMaze_UMaze-v3 with the maps of their cfg_framework/config_maze.yaml
through their GymMaze, or our PointMaze-Wall-v3 and PointMaze-S-v3. Each env is made once and reset with seeds
0-4 (fetch and maze: 0-9) in turn (what one reset leaves to the next stays in), and every episode runs the env's
whole horizon (50 Fetch and Panda steps, 500 maze steps), stepping on past a termination. Seeds 0-4 step uniform
actions drawn with numpy seed 100 + reset seed; seeds 5-9 a scripted policy in closed loop (push on Fetch, walk
on the mazes), so that some episodes succeed. Saved per episode: observation, achieved and desired goal (reset
row, then one row a step), reward, terminated, truncated and success (as the task env returns them), the actions,
and for MuJoCo envs the simulator state after the reset. ``--from-state`` sets that state, and the desired goal,
from another file after each reset and steps that file's actions, so the steps compare the dynamics alone.
``--compare`` prints, per field, the largest |difference| at the reset and over the steps, and in how many
episodes and from which step they differ.
"""

import argparse
import json
import os
from collections import deque

import numpy as np

SEEDS = range(5)
# seeds 5-9, so that episodes succeed: scripted actions, closed loop, with noise N(0, 0.1): on Fetch push(), on the
# mazes walk()
MORE_SEEDS = range(5, 10)
FIELDS = ("observation", "achieved_goal", "desired_goal", "reward", "terminated", "truncated", "success")
MJ_STATE = ("time", "qpos", "qvel", "act", "ctrl", "qacc_warmstart", "mocap_pos", "mocap_quat")  # what mjData keeps
# name in the saved file -> (ours, the authors' task and maze_map of cfg_framework/config_maze.yaml)
ENVS = {"panda": {"PandaPush": ("PandaPush-v3", ("PandaPush-v3", None)),
                  "PandaSlide": ("PandaSlide-v3", ("PandaSlide-v3", None))},
        "fetch": {"FetchPush": ("FetchPush-v4", ("FetchPush-v2", None))},
        "maze": {"PointMaze-Wall": ("PointMaze-Wall-v3", ("PointMaze_UMaze-v3", "7x7_wall")),
                 "PointMaze-S": ("PointMaze-S-v3", ("PointMaze_UMaze-v3", "7x7_S"))}}
# replay checks only (replay_authors.py, replay_ours.py): FetchSlide, for the authors' HER strategy final_valid
REPLAY_ONLY = {"FetchSlide": ("FetchSlide-v4", ("FetchSlide-v2", None))}
OUR_IDS = {name: ours for envs in [*ENVS.values(), REPLAY_ONLY] for name, (ours, _) in envs.items()}
AUTHORS_TASKS = {name: theirs for envs in [*ENVS.values(), REPLAY_ONLY] for name, (_, theirs) in envs.items()}


def authors_task(task_name: str, maze: str | None):
    """The authors' task env (GymPanda, GymFetch or GymMaze) as their logger configures it from
    cfg_exp/single/config.yaml: max_ep_len from cfg_framework/config_tasks.yaml, the maze map from
    cfg_framework/config_maze.yaml. Needs their code folder as the working directory and on the path."""
    import yaml
    from rltrain.taskenvs.builder import make_taskenv

    def load(name):
        with open(name) as f:
            return yaml.safe_load(f)

    cfg, fw = load("cfg_exp/single/config.yaml"), load("cfg_framework/config_framework.yaml")
    tasks, mazes = load("cfg_framework/config_tasks.yaml"), load("cfg_framework/config_maze.yaml")["mazes"]
    env_name = {"Panda": "gympanda", "Fetch": "gymfetch"}.get(task_name[:5], "gymmaze")
    cfg["environment"]["name"], cfg["environment"]["task"]["name"] = env_name, task_name
    cfg["sampler"]["max_ep_len"] = tasks[env_name][task_name]["max_ep_len"]
    if maze:
        params = cfg["environment"]["task"]["params"]["gymmaze"]
        params["maze_map"], params["continuing_task"] = mazes[maze]["maze_map"], False
    task = make_taskenv(cfg, fw)  # its config and config_framework stay on it
    task.env = KeepDict(task.env)
    return task


class KeepDict:
    """Passes an env through, keeping the dict observation of its last step (the authors' task env flattens it)."""

    def __init__(self, env):
        self.env, self.last = env, None

    def step(self, action):
        self.last = self.env.step(action)
        return self.last

    def __getattr__(self, name):
        return getattr(self.env, name)


def sim(u):
    """(model, data) of a MuJoCo goal env: PointMaze keeps them in its point_env."""
    owner = u.point_env if hasattr(u, "point_env") else u
    return owner.model, owner.data


def set_state(u, saved: dict, goal: np.ndarray) -> dict:
    """Sets the simulator state and the desired goal saved by another run; returns the dict observation after."""
    import mujoco

    model, data = sim(u)
    for key in MJ_STATE:
        value = getattr(data, key)
        if np.shape(value) != saved[key].shape:
            raise ValueError(f"--from-state: {key} has shape {saved[key].shape} there, {np.shape(value)} here")
        if key == "time":
            data.time = float(saved[key])
        else:
            value[:] = saved[key]
    u.goal = goal.copy()
    mujoco.mj_forward(model, data)
    return u._get_obs(u.point_env._get_obs()[0]) if hasattr(u, "point_env") else u._get_obs()


def push(o: np.ndarray, t: int, grip: slice, obj: slice, noise: np.ndarray) -> np.ndarray:
    """A scripted push on Panda (3-D actions) or Fetch (4-D, the fingers kept closed): the hand to the point 5 cm
    behind the object (Fetch: from 5 cm above it), then on towards the goal. o: observation then desired goal."""
    hand, box, goal = o[grip], o[obj], o[-3:]
    if len(noise) == 3:  # Panda: along the line object - goal in 3-D (the first replay check's pushes)
        behind = box + 0.05 * (box - goal) / (np.linalg.norm(box - goal) + 1e-9)
        target = behind if np.linalg.norm(hand[:2] - behind[:2]) > 0.02 and t < 25 else goal
        return np.clip(10 * (target - hand) + noise, -1, 1)
    away = np.r_[box[:2] - goal[:2], 0] / (np.linalg.norm(box[:2] - goal[:2]) + 1e-9)
    behind = box + 0.05 * away
    gap = np.linalg.norm(hand[:2] - behind[:2])
    target = behind + [0, 0, 0.05 * (gap > 0.04)] if gap > 0.02 and t < 25 else goal
    return np.clip(np.r_[10 * (target - hand), -1] + noise, -1, 1)


def cells_to_goal(maze, goal: np.ndarray) -> dict:
    """Steps along free cells from every reachable cell to the goal's cell (breadth first)."""
    start = tuple(int(x) for x in maze.cell_xy_to_rowcol(goal))
    steps, frontier = {start: 0}, deque([start])
    while frontier:
        i, j = frontier.popleft()
        for cell in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if cell not in steps and maze.maze_map[cell[0]][cell[1]] != 1:
                steps[cell] = steps[(i, j)] + 1
                frontier.append(cell)
    return steps


def walk(o: np.ndarray, maze, steps: dict, noise: np.ndarray) -> np.ndarray:
    """PointMaze: towards the centre of the neighbouring cell nearer the goal (the goal itself in its cell), damped."""
    pos, vel, goal = o[0:2], o[2:4], o[-2:]
    i, j = (int(x) for x in maze.cell_xy_to_rowcol(pos))
    here = steps.get((i, j), 0)  # 0: in the goal's cell (or, rounding at a wall, outside the free cells)
    near = [c for c in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)) if steps.get(c, here) < here]
    target = maze.cell_rowcol_to_xy(np.array(near[0])) if near else goal
    return np.clip(2 * (target - pos) - 0.5 * vel + noise, -1, 1)


def row(obs: dict, *step) -> dict:
    """One row of an episode: the dict observation, then (reward, terminated, truncated, success) after a step."""
    values = dict(observation=obs["observation"], achieved_goal=obs["achieved_goal"], desired_goal=obs["desired_goal"])
    return values | dict(zip(FIELDS[3:], step))


def trajectories(family: str, authors: bool, from_state, authors_id: str | None = None) -> tuple[dict, dict]:
    """{name.seed.field: array} for every env of the family and every reset seed, and what ran them."""
    from importlib.metadata import version

    import gymnasium as gym

    out, meta = {}, {"gymnasium": gym.__version__, "numpy": np.__version__, "envs": {}}
    for name, (our_id, theirs) in ENVS[family].items():
        task = None
        if family == "panda":
            import panda_gym  # noqa: F401

            env = gym.make(our_id)
        elif authors:
            import gymnasium_robotics  # noqa: F401

            theirs = (authors_id, None) if authors_id else theirs
            task = authors_task(*theirs)
            env = task.env
        else:
            import curriculum

            curriculum.register_paper_mazes()
            env = curriculum.make_env(our_id, 0, True)
        if family != "panda":
            meta["gymnasium-robotics"], meta["mujoco"] = version("gymnasium-robotics"), version("mujoco")
        meta["envs"][name] = " ".join(x for x in theirs if x) if task else our_id
        if family == "fetch":
            meta["FetchPush ids registered"] = sorted(k for k in gym.registry if k.startswith("FetchPush-"))
        u = env.unwrapped
        if family == "maze":  # the map as the env holds it, and its reset and goal cells (row, column)
            cells = [sorted(u.maze.cell_xy_to_rowcol(xy).tolist() for xy in locations)
                     for locations in (u.maze.unique_reset_locations, u.maze.unique_goal_locations)]
            meta.setdefault("maps", {})[name] = dict(maze_map=[[str(c) for c in r] for r in u.maze.maze_map],
                                                     reset_cells=cells[0], goal_cells=cells[1])
        for seed in [*SEEDS, *(MORE_SEEDS if family != "panda" else [])]:
            obs, _ = env.reset(seed=seed)
            key = f"{name}.{seed}"
            if family != "panda":
                state = {k: np.copy(getattr(sim(u)[1], k)) for k in MJ_STATE}
                if from_state is not None:
                    state = {k: from_state[f"{key}.state_{k}"] for k in MJ_STATE}
                    obs = set_state(u, state, from_state[f"{key}.desired_goal"][0])
                out.update({f"{key}.state_{k}": np.asarray(v, np.float64) for k, v in state.items()})
            rng, rows, actions = np.random.default_rng(100 + seed), [row(obs)], []
            steps = cells_to_goal(u.maze, obs["desired_goal"]) if family == "maze" else None
            for t in range(env.spec.max_episode_steps):
                if from_state is not None:  # the other run's actions
                    a = from_state[f"{key}.action"][t].astype(np.float32)
                elif seed in MORE_SEEDS:
                    o = np.concatenate((obs["observation"], obs["desired_goal"]))
                    if family == "fetch":
                        a = push(o, t, slice(0, 3), slice(3, 6), rng.normal(0, 0.1, 4)).astype(np.float32)
                    else:
                        a = walk(o, u.maze, steps, rng.normal(0, 0.1, 2)).astype(np.float32)
                else:
                    a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                actions.append(a)
                if task is not None:  # the authors' task env: their reward, terminated and info
                    _, r, terminated, truncated, info = task.step(a)
                    obs = env.last[0]
                else:
                    obs, r, terminated, truncated, info = env.step(a)
                rows.append(row(obs, r, terminated, truncated, info.get("success", info.get("is_success"))))
            for field in FIELDS:
                out[f"{key}.{field}"] = np.array([x[field] for x in rows if field in x], np.float64)
            out[f"{key}.action"] = np.array(actions, np.float64)
    return out, meta


def summary(xa: list, xb: list, reset_row: bool) -> list[str]:
    """The table's cells for one field: its episodes in a and in b, row by row (row 0 the reset if reset_row)."""
    d = [np.abs(p - q).reshape(len(p), -1) for p, q in zip(xa, xb)]
    per_row = [x.max(axis=1) for x in d]
    steps = [x[1:] if reset_row else x for x in d]
    first = [np.flatnonzero(x) for x in per_row]
    first = min((int(x[0]) + (not reset_row) for x in first if len(x)), default="-")
    return [f"{max(x[0] for x in per_row):.2e}" if reset_row else "-",
            f"{max(x.max() for x in steps):.2e}" if steps[0].size else "-",
            f"{np.mean([x.mean() for x in steps]):.1e}" if steps[0].size else "-",
            f"{sum(int((x > 0).sum()) for x in per_row)}/{sum(map(len, per_row))}",
            f"{sum(bool(x.any()) for x in per_row)}/{len(d)}", str(first),
            "" if reset_row else f"{sum(p.sum() for p in xa):g} / {sum(q.sum() for q in xb):g}"]


def compare(path_a: str, path_b: str) -> None:
    """Per env and field: the largest |a - b| at the reset row and over the steps, the mean over the steps, how many
    rows and episodes differ, and the first row that does (0: the reset); for the step fields their sums in a, b."""
    a, b = np.load(path_a), np.load(path_b)
    meta = [json.loads(str(f["meta"])) for f in (a, b)]
    for tag, path, m in zip("ab", (path_a, path_b), meta):
        libs = ", ".join(f"{k} {v}" for k, v in m.items() if k not in ("envs", "maps"))
        print(f"{tag}: {os.path.basename(path)}: {', '.join(m['envs'].values())}; {libs}")
    widths = (22, 13, 13, 10, 13, 9, 10, 22)
    header = ("field", "reset max|d|", "steps max|d|", "mean|d|", "rows differ", "episodes", "first row",
              "sum a / sum b")
    for name in meta[0]["envs"]:
        seeds = [s for s in [*SEEDS, *MORE_SEEDS] if f"{name}.{s}.reward" in a.files]
        print(f"\n{name}: a {meta[0]['envs'][name]} against b {meta[1]['envs'][name]}, reset seeds "
              f"{seeds[0]}-{seeds[-1]}, {len(a[f'{name}.{seeds[0]}.reward'])} steps each")
        if "maps" in meta[0]:
            compare_maps(*(m["maps"][name] for m in meta))
        print("  " + header[0].ljust(widths[0]) + "".join(h.rjust(w) for h, w in zip(header[1:], widths[1:])))
        states = [f"state_{k}" for k in MJ_STATE if f"{name}.{seeds[0]}.state_{k}" in a.files]
        for field in [*FIELDS, "action", *states]:
            xa, xb = [[f[f"{name}.{s}.{field}"] for s in seeds] for f in (a, b)]
            if field.startswith("state_"):  # one row: the state after the reset
                xa, xb = [[np.atleast_1d(x)[None] for x in xs] for xs in (xa, xb)]
            if any(p.shape != q.shape for p, q in zip(xa, xb)):
                print(f"  {field:<22} shapes differ: {xa[0].shape} against {xb[0].shape}")
            elif xa[0].size == 0:
                print(f"  {field:<22} empty in both")
            else:
                cells = summary(xa, xb, reset_row=field in FIELDS[:3] or field.startswith("state_"))
                print("  " + field.ljust(widths[0]) + "".join(c.rjust(w) for c, w in zip(cells, widths[1:])))
        first = [[next((str(i + 1) for i, x in enumerate(f[f"{name}.{s}.success"]) if x), "-") for s in seeds]
                 for f in (a, b)]
        print(f"  first success step per episode (seeds {seeds[0]}-{seeds[-1]}): a {' '.join(first[0])}; "
              f"b {' '.join(first[1])}")
        k = a[f"{name}.{seeds[0]}.desired_goal"].shape[1]  # the gripper's, end effector's or point's position
        speed = [np.mean([np.linalg.norm(np.diff(f[f"{name}.{s}.observation"][:, :k], axis=0), axis=1).mean()
                          for s in seeds]) for f in (a, b)]
        print(f"  motion per step of observation[:{k}] (the robot's position), mean: a {speed[0]:.5f}, "
              f"b {speed[1]:.5f}")
        at_reset = np.max([np.abs(a[f"{name}.{s}.observation"][0] - b[f"{name}.{s}.observation"][0]) for s in seeds], 0)
        if at_reset.any():
            print("  observation entries that differ at the reset (index: max|d|): "
                  + ", ".join(f"{i}: {at_reset[i]:.2e}" for i in np.flatnonzero(at_reset)))
        steps = np.max([np.abs(a[f"{name}.{s}.observation"][1:] - b[f"{name}.{s}.observation"][1:]).max(0)
                        for s in seeds], 0)
        top = np.argsort(-steps)[:4]
        print("  observation entries that differ most over the steps (index: max|d|): "
              + ", ".join(f"{i}: {steps[i]:.2e}" for i in top))


def compare_maps(a: dict, b: dict) -> None:
    """A maze's map in a and in b, row by row, the cells that differ, and whether the reset and goal cells agree."""
    rows_a, rows_b = a["maze_map"], b["maze_map"]
    print("  maze map (1 wall, 0 free, r reset, g goal), a | b:")
    for row_a, row_b in zip(rows_a, rows_b):
        print(f"    {' '.join(row_a):<16}| {' '.join(row_b)}")
    if [len(r) for r in rows_a] != [len(r) for r in rows_b]:
        print(f"  map shapes differ: {len(rows_a)} rows against {len(rows_b)}")
    else:
        differ = [(i, j) for i, r in enumerate(rows_a) for j, c in enumerate(r) if c != rows_b[i][j]]
        print(f"  map cells that differ: {len(differ)} {differ or ''}")
    for key in ("reset_cells", "goal_cells"):
        agree = "the same" if a[key] == b[key] else f"DIFFERENT: {b[key]}"
        print(f"  {key.replace('_', ' ')} in a: {[tuple(c) for c in a[key]]}; b: {agree}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("family", nargs="?", choices=sorted(ENVS), help="the envs to step")
    parser.add_argument("out", nargs="?", help="the .npz file to write")
    parser.add_argument("--authors", action="store_true", help="through the authors' task env (fetch, maze)")
    parser.add_argument("--authors-id", help="with --authors, fetch: their task env on this id in place of "
                        "FetchPush-v2 (FetchPush-v4 needs fetch_tasks.patch in their code and gymnasium-robotics 1.3+)")
    parser.add_argument("--from-state", help="a file whose reset states and goals replace each reset's")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two saved files")
    args = parser.parse_args()
    if args.compare:
        compare(*args.compare)
    elif not args.family or not args.out:
        parser.error("give FAMILY and OUT, or --compare A B")
    elif args.family == "panda" and (args.authors or args.from_state):
        parser.error("panda runs through gym.make in either venv: --authors and --from-state are for fetch, maze")
    elif args.authors_id and (args.family != "fetch" or not args.authors):
        parser.error("--authors-id goes with fetch --authors")
    else:
        from_state = np.load(args.from_state) if args.from_state else None
        out, meta = trajectories(args.family, args.authors, from_state, args.authors_id)
        np.savez(args.out, meta=np.array(json.dumps(meta)), **out)
        print(json.dumps(meta))
