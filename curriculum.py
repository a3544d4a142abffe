"""E2H-ISE curriculum and environment adapters for HiER / HiER+ (Horvath et al., IEEE Access 2024).

E2H-ISE (Section IV-B) controls the entropy of the initial state-goal distribution mu_0 with one
number c in [0, 1]: c = 1 is the env's own (uniform) mu_0, c = 0 its centre point, and values in
between shrink mu_0 around that centre. c starts at 0 (Algorithm 1 line 1) and is updated once per
training episode, before the next reset (line 19). Evaluation always uses c = 1 on a separate env.

This module holds everything of the project that knows about environments, and the run state a checkpoint
keeps beside the networks. In this order, each under a header:

1. E2H-ISE, the c schedule: ``ISECurriculum`` -- ``predefined`` profile, ``self-paced`` (Eq. 5),
   ``control`` (Eq. 6) and ``control-adaptive`` (Eqs. 6-7).
2. E2H-ISE, c applied to mu_0: ``E2HISEWrapper`` for the three supported env families -- panda-gym
   (task ranges), gymnasium-robotics Fetch (object/target ranges) and PointMaze (reset/goal cells and their
   jitter); at c = 1 the env's own code runs untouched. Then the wrapper's helpers.
3. Env adapters: ``env_family`` / ``goal_env_functions`` -- vectorised reward and termination of a goal env,
   as HER relabelling (``buffers.py``) needs them, and ``off_table`` for its final_valid; ``SuccessEndsEpisode``;
   ``make_env``, the training scripts' env.
4. The paper's mazes: ``register_paper_mazes`` -- its two PointMaze maps with the reward of Eq. 1.
5. Helpers: the parameter check, and ``rng_state`` / ``plain`` -- what a checkpoint holds beside the
   networks: the state of every RNG the run draws from (the env's action space too), and numpy state
   (buffers, curriculum) as tensors.
"""


from __future__ import annotations

import math
import os
import random
import sys
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
import torch

from buffers import PROFILES, Window, profile


@contextmanager
def quiet():
    """Silence what C extensions print to stdout / stderr inside the block (pybullet's build time and argv lines,
    gymnasium-robotics' import notice); Python exceptions still propagate and are shown."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved, devnull = (os.dup(1), os.dup(2)), os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            os.dup2(devnull, fd)
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        for fd in (1, 2):
            os.dup2(saved[fd - 1], fd)
        for fd in (*saved, devnull):
            os.close(fd)


with quiet():  # importing them registers their envs (and prints)
    from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv
    from gymnasium_robotics.envs.maze.maps import GOAL as G
    from gymnasium_robotics.envs.maze.maps import RESET as R
    from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv
    from panda_gym.envs.core import RobotTaskEnv


# ---------------------------------------------------------------------------------------------------
# 1. E2H-ISE: the c schedule (Section IV-B, Eqs. 5-7)
# ---------------------------------------------------------------------------------------------------
ISE_MODES = ("none", "predefined", "self-paced", "control", "control-adaptive")
DEFAULT_DELTA = {"self-paced": 0.05, "control": 0.01, "control-adaptive": 0.01}  # paper defaults of delta


class ISECurriculum:
    """The c schedule of E2H-ISE (Section IV-B). Call ``update`` once per finished training episode."""

    def __init__(self, mode: str, total_timesteps: int, *, z_sat=0.8, profile="linear", psi_low=0.2,
                 psi_high=0.8, delta=None, w=20, psi=0.8, psi_shift=0.2, psi_max=0.9, eval_w=3):
        _check(mode in ISE_MODES, f"--ise must be one of {ISE_MODES}, got {mode!r}")
        _check(int(total_timesteps) == total_timesteps and total_timesteps >= 1,
               f"--total-timesteps must be an integer >= 1, got {total_timesteps}")
        _check(0.0 < z_sat <= 1.0, f"--ise-z-sat must be in (0, 1], got {z_sat}")
        _check(profile in PROFILES, f"--ise-profile must be one of {PROFILES}, got {profile!r}")
        for flag, value in (("--ise-psi-low", psi_low), ("--ise-psi-high", psi_high), ("--ise-psi", psi),
                            ("--ise-psi-shift", psi_shift), ("--ise-psi-max", psi_max)):
            _check(0.0 <= value <= 1.0, f"{flag} must be in [0, 1], got {value}")
        _check(psi_low <= psi_high, f"--ise-psi-low must be <= --ise-psi-high, got {psi_low} > {psi_high}")
        delta = DEFAULT_DELTA.get(mode) if delta is None else delta  # None for modes that do not use it
        _check(delta is None or 0.0 < delta <= 1.0, f"--ise-delta must be in (0, 1], got {delta}")
        for flag, value in (("--ise-w", w), ("--ise-eval-w", eval_w)):
            _check(int(value) == value and value >= 1, f"{flag} must be >= 1, got {value}")

        self.mode, self.total_timesteps = mode, int(total_timesteps)
        self.z_sat, self.profile = float(z_sat), profile
        self.psi_low, self.psi_high, self.delta = float(psi_low), float(psi_high), delta
        self.w, self.psi, self.psi_max = int(w), float(psi), float(psi_max)
        self.psi_shift = float(psi_shift)  # Delta of Eq. 7
        self.c = 1.0 if mode == "none" else 0.0  # Alg. 1 line 1: c <- 0
        self.j = 0  # training episodes seen
        self.window = Window(self.w)  # P_train,w: the last w training successes
        self.eval_window = Window(int(eval_w))  # the last eval_w evaluation success rates (Eq. 7)

    @property
    def psi_j(self) -> float:
        """Target success rate of the control modes: psi (Eq. 6) or the adaptive psi_j (Eq. 7)."""
        if self.mode == "control-adaptive":
            return min(self.psi_max, self.psi_shift + self.eval_window.mean())  # Eq. 7 (mean 0 before any eval)
        return self.psi

    def update(self, success: bool, global_step: int) -> float:
        """Record a finished training episode and return the c for the next one (Alg. 1 line 19)."""
        self.j += 1
        self.window.append(float(success))
        if self.mode == "predefined":
            self.c = min(1.0, profile(global_step / (self.z_sat * self.total_timesteps), self.profile))
        elif self.mode == "self-paced" and self.window.full():
            p_train = self.window.mean()
            if p_train > self.psi_high:  # Eq. 5: self-paced c update, case 1
                self.c = min(1.0, self.c + self.delta)
            elif p_train < self.psi_low:  # Eq. 5, case 2
                self.c = max(0.0, self.c - self.delta)
            else:  # Eq. 5, case 3: c unchanged, the window keeps sliding
                return self.c
            self.window.clear()  # after any update of c: empty P_train,w, restart after w new episodes
        elif self.mode in ("control", "control-adaptive") and self.j > self.w:  # updates only if j > w
            step = self.delta if self.window.mean() >= self.psi_j else -self.delta  # Eq. 6
            self.c = min(1.0, max(0.0, self.c + step))
        return self.c

    def record_eval(self, success_rate: float) -> None:
        """Feed the success rate of an evaluation (used by control-adaptive, Eq. 7)."""
        _check(0.0 <= success_rate <= 1.0, f"eval success rate must be in [0, 1], got {success_rate}")
        self.eval_window.append(float(success_rate))

    def state_dict(self) -> dict:
        return {"mode": self.mode, "c": self.c, "j": self.j, "window": self.window.state_dict(),
                "eval_window": self.eval_window.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        _check(d["mode"] == self.mode, f"--ise {self.mode!r} cannot load a state saved with --ise {d['mode']!r}")
        self.c, self.j = float(d["c"]), int(d["j"])
        self.window.load_state_dict(d["window"])
        self.eval_window.load_state_dict(d["eval_window"])


# ---------------------------------------------------------------------------------------------------
# 2. E2H-ISE: c applied to mu_0, per env family
# ---------------------------------------------------------------------------------------------------
class E2HISEWrapper(gym.Wrapper):
    """Applies E2H-ISE's c to the env's initial state-goal distribution mu_0 at every reset.

    Per family (the env's own attributes are scaled only during reset and restored right after; at c = 1
    nothing is touched, so mu_0 is exactly the env's own):
    * panda-gym: task.obj_range_low/high and task.goal_range_low/high shrink by c around the authors' centres:
      the midpoint in x-y and, for tasks with an object, the table in z (the low end of the z range), so at c = 0
      the goal lies on the object and PickAndPlace's goal height range [0, 0.2 c] grows with c. panda-gym then
      samples with its own rules (e.g. PickAndPlace's 30 % table goals). Robot start unchanged.
    * Fetch: obj_range and target_range scale by c, and so does the object's minimum distance to the gripper.
    * PointMaze: goal and reset cells are drawn among the ceil(c n) cells nearest the centroid of their set
      (reset never in the goal's cell), and the jitter position_noise_range scales by c.
    """

    def __init__(self, env, c: float = 1.0):
        super().__init__(env)
        self.family = env_family(env)
        _check(self.family is not None,
               f"--ise: no E2H-ISE adapter for this env ({env.unwrapped}); supported: panda-gym, Fetch, PointMaze")
        u = env.unwrapped
        if self.family == "panda":
            _check(any(hasattr(u.task, low) and hasattr(u.task, high) for low, high in PANDA_RANGES),
                   f"--ise: no E2H-ISE adapter for this env ({u}): its task has no obj/goal ranges")
        if self.family == "maze":
            self._goal_order = _centre_first(u.maze.unique_goal_locations)
            self._reset_order = _centre_first(u.maze.unique_reset_locations)
        self.set_c(c)

    @property
    def c(self) -> float:
        return self._c

    def set_c(self, c: float) -> None:
        """Set c; it takes effect at the next reset."""
        _check(0.0 <= c <= 1.0, f"--ise: c must be in [0, 1], got {c}")
        self._c = float(c)

    def reset(self, *, seed=None, options=None):
        if self._c == 1.0:  # the env's own mu_0, its own code path
            return self.env.reset(seed=seed, options=options)
        with self._scaled_mu0(self._c):
            return self.env.reset(seed=seed, options=options)

    def _scaled_mu0(self, c: float):
        """A context in which the unwrapped env samples from mu_0(c)."""
        u = self.env.unwrapped
        if self.family == "panda":
            ranges, has_object = {}, hasattr(u.task, "obj_range_low")
            for low_name, high_name in PANDA_RANGES:
                if hasattr(u.task, low_name) and hasattr(u.task, high_name):
                    low, high = np.asarray(getattr(u.task, low_name)), np.asarray(getattr(u.task, high_name))
                    centre = (low + high) / 2
                    if has_object:
                        centre[2:] = low[2:]  # the authors' centre: on the table, so the goal starts on the object
                    ranges[low_name] = centre - c * (centre - low)
                    ranges[high_name] = centre + c * (high - centre)
            return _patched(u.task, **ranges)

        if self.family == "fetch":
            scaled = {"obj_range": u.obj_range * c, "target_range": u.target_range * c}
            if u.has_object:
                scaled["_reset_sim"] = lambda: _fetch_reset_sim(u, c)
            return _patched(u, **scaled)

        # maze: the env's reset draws its goal, then its reset position, through these two methods
        cell = u.maze.maze_size_scaling
        goals = self._goal_order[:_n_cells(c, len(self._goal_order))]
        n_reset = _n_cells(c, len(self._reset_order))

        def generate_target_goal():
            return goals[u.np_random.integers(low=0, high=len(goals))].copy()

        def generate_reset_pos():
            # the env's own rule (a reset position > 0.5 cell from the goal): never the goal's cell, never a loop
            apart = [p for p in self._reset_order if np.linalg.norm(p - u.goal) > 0.5 * cell][:n_reset]
            if not apart:
                raise RuntimeError("E2H-ISE: this maze has no reset cell apart from the goal cell")
            return apart[u.np_random.integers(low=0, high=len(apart))].copy()

        return _patched(u, generate_target_goal=generate_target_goal, generate_reset_pos=generate_reset_pos,
                        position_noise_range=u.position_noise_range * c)


PANDA_RANGES = (("obj_range_low", "obj_range_high"), ("goal_range_low", "goal_range_high"))
FETCH_OBJECT_MIN_DIST = 0.1  # Fetch _reset_sim: the object starts >= 0.1 from the gripper (xy)


@contextmanager
def _patched(obj, **attrs):
    """Set attributes of obj inside a with block, then put the original objects back exactly."""
    missing = object()
    saved = {name: obj.__dict__.get(name, missing) for name in attrs}
    try:
        for name, value in attrs.items():
            setattr(obj, name, value)
        yield
    finally:
        for name, value in saved.items():
            if value is missing:
                delattr(obj, name)  # drop an instance override of a class method
            else:
                setattr(obj, name, value)


def _centre_first(points):
    """Cells (xy) ordered by distance to the centroid of their set; ties keep the map's order."""
    pts = np.array(points, dtype=np.float64)
    d = np.round(np.linalg.norm(pts - pts.mean(axis=0), axis=1), 9)
    return [points[i] for i in np.argsort(d, kind="stable")]


def _n_cells(c: float, n: int) -> int:
    """ceil(c * n), at least one cell."""
    return max(1, math.ceil(round(c * n, 9)))


def _fetch_reset_sim(u, c: float) -> bool:
    """Fetch's _reset_sim with the object offset drawn from c times the env's own distribution.

    The env draws offset ~ U(-obj_range, obj_range)^2 until |offset| >= 0.1, which never succeeds for a
    small obj_range. Here obj_range is already scaled by c and the minimum distance is scaled too, so the
    accepted region is the env's scaled by c (same acceptance rate) and c = 0 gives offset 0 at once.
    """
    with _patched(u, has_object=False):
        type(u)._reset_sim(u)  # the env's own sim reset, without its object placement
    while True:
        offset = u.np_random.uniform(-u.obj_range, u.obj_range, size=2)
        if np.linalg.norm(offset) >= FETCH_OBJECT_MIN_DIST * c:
            break
    qpos = u._utils.get_joint_qpos(u.model, u.data, "object0:joint")
    qpos[:2] = u.initial_gripper_xpos[:2] + offset
    u._utils.set_joint_qpos(u.model, u.data, "object0:joint", qpos)
    u._mujoco.mj_forward(u.model, u.data)
    return True


# ---------------------------------------------------------------------------------------------------
# 3. Env adapters: family, vectorised reward / termination (for HER), the scripts' env
# ---------------------------------------------------------------------------------------------------
# Eq. 2's predefined lambda, start and end, per family: the values of the authors' experiment configs ("Panda: -50;
# Gym: -100" to -10, Gym being their Fetch and PointMaze runs), not scaled by the horizon. The paper states only
# Panda's -50 to -10. Other envs: -H to -H/5.
PREDEFINED_LAMBDA = {"panda": (-50.0, -10.0), "fetch": (-100.0, -10.0), "maze": (-100.0, -10.0)}


def env_family(env) -> str | None:
    """"panda", "fetch" or "maze" from the type of env.unwrapped; None for any other env."""
    u = env.unwrapped
    if isinstance(u, RobotTaskEnv):
        return "panda"
    if isinstance(u, MujocoFetchEnv):
        return "fetch"
    if isinstance(u, PointMazeEnv):
        return "maze"
    return None


def success_key(env) -> str:
    """The info key of success: PointMaze says "success", panda-gym and Fetch "is_success"."""
    return "success" if env_family(env) == "maze" else "is_success"


FETCH_OFF_TABLE_Z = 0.35  # the authors' final_valid: an object below z = 0.35 fell off the table (its top: z 0.42)


def off_table(env):
    """The test of achieved goals off the table, (n, 3) -> bool (n,), that HER's final_valid needs: Fetch only
    (the object's z below FETCH_OFF_TABLE_Z); None for the other families."""
    if env_family(env) != "fetch":
        return None
    return lambda achieved_goal: np.asarray(achieved_goal)[:, 2] < FETCH_OFF_TABLE_Z


def _vectorised(fn):
    """fn(achieved_goal, desired_goal) on (n, g) arrays -> float32 (n,); row by row where fn is not vectorised."""

    def f(achieved_goal, desired_goal):
        ag, dg = np.asarray(achieved_goal), np.asarray(desired_goal)
        try:
            out = np.asarray(fn(ag, dg), dtype=np.float32)
        except Exception:  # e.g. an assert on the shapes of single goals
            out = None
        if out is None or out.shape != ag.shape[:1]:
            out = np.array([fn(a, d) for a, d in zip(ag, dg)], dtype=np.float32).reshape(len(ag))
        return out

    return f


def _never(achieved_goal, desired_goal):
    return np.zeros(len(achieved_goal), dtype=np.float32)


def goal_env_functions(env, success_ends_episode: bool = True):
    """(compute_reward, compute_terminated, success_key) of a goal env; both functions map (n, g), (n, g) -> (n,).

    ``success_ends_episode`` (the authors' protocol): a success is terminal on every family, so HER's relabelled
    terminated flag is the success test; otherwise Fetch and continuing mazes never terminate (their own rule)."""
    space = env.observation_space
    keys = {"observation", "achieved_goal", "desired_goal"}
    env_id = env.spec.id if env.spec is not None else str(env)
    _check(isinstance(space, gym.spaces.Dict) and keys <= set(space.spaces),
           f"--env-id {env_id!r} is not a goal env: its observation space must be a Dict with keys {sorted(keys)}")
    try:
        env_reward = env.get_wrapper_attr("compute_reward")  # a reward-shifting wrapper's own, if any
    except AttributeError:
        raise ValueError(f"--env-id {env_id!r} is not a goal env: it has no compute_reward") from None
    compute_reward = _vectorised(lambda ag, dg: env_reward(ag, dg, {}))
    family, u, key = env_family(env), env.unwrapped, success_key(env)

    if family == "panda":  # RobotTaskEnv.step: terminated = task.is_success(achieved, desired)
        return compute_reward, _vectorised(u.task.is_success), key
    if family == "fetch":  # Fetch tasks are continuing: terminated only by SuccessEndsEpisode
        return compute_reward, _vectorised(u._is_success) if success_ends_episode else _never, key
    if family == "maze":  # MazeEnv.compute_terminated: episodic tasks end when |achieved - desired| <= 0.45
        if u.continuing_task and not success_ends_episode:
            return compute_reward, _never, key

        def maze_terminated(achieved_goal, desired_goal):  # = MazeEnv's success test
            d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
            return (d <= MAZE_GOAL_RADIUS).astype(np.float32)

        return compute_reward, maze_terminated, key

    try:  # any other goal env: its own compute_terminated, one row at a time
        env_terminated = env.get_wrapper_attr("compute_terminated")
    except AttributeError:
        return compute_reward, _never, key

    def compute_terminated(achieved_goal, desired_goal):
        rows = zip(np.asarray(achieved_goal), np.asarray(desired_goal))
        return np.array([bool(env_terminated(a, d, {})) for a, d in rows], dtype=np.float32)

    return compute_reward, compute_terminated, key


class SuccessEndsEpisode(gym.Wrapper):
    """terminated = terminated or success (authors' protocol: their Fetch wrapper ends episodes on success;
    panda-gym and the paper's episodic mazes already do). Truncation by the time limit is unchanged."""

    def __init__(self, env):
        super().__init__(env)
        self.success_key = success_key(env)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, bool(terminated or info.get(self.success_key, False)), truncated, info


def make_env(env_id: str, seed: int, success_ends: bool, ise: bool = False, video_dir: str | None = None):
    """The training scripts' env: one goal env, a success ending its episode (``success_ends``), E2H-ISE
    wrapping the training env only (evaluation keeps mu_0: c = 1), every episode recorded into ``video_dir``."""
    with quiet():  # pybullet prints its argv when a panda-gym env connects
        env = gym.make(env_id, render_mode="rgb_array") if video_dir else gym.make(env_id)
    if video_dir:
        env = gym.wrappers.RecordVideo(env, video_dir, episode_trigger=lambda e: True, disable_logger=True)
    if success_ends:
        env = SuccessEndsEpisode(env)
    if ise:
        env = E2HISEWrapper(env)
    env.action_space.seed(seed)
    return env


# ---------------------------------------------------------------------------------------------------
# 4. The paper's mazes (Section V-E, Fig. 11)
# ---------------------------------------------------------------------------------------------------
WALL_MAZE = [[1, 1, 1, 1, 1, 1, 1],
             [1, R, R, 0, G, G, 1],
             [1, R, R, 1, G, G, 1],
             [1, R, R, 1, G, G, 1],
             [1, R, R, 1, G, G, 1],
             [1, R, R, 0, G, G, 1],
             [1, 1, 1, 1, 1, 1, 1]]
S_MAZE = [[1, 1, 1, 1, 1, 1, 1],
          [1, R, 1, 0, 0, G, 1],
          [1, R, 1, 0, 1, G, 1],
          [1, R, 1, 0, 1, G, 1],
          [1, R, 1, 0, 1, G, 1],
          [1, R, 0, 0, 1, G, 1],
          [1, 1, 1, 1, 1, 1, 1]]
PAPER_MAZES = {"PointMaze-Wall-v3": WALL_MAZE, "PointMaze-S-v3": S_MAZE}
MAZE_GOAL_RADIUS = 0.45  # PointMaze: success (and, episodic, termination) iff |achieved - desired| <= 0.45


class PaperPointMazeEnv(PointMazeEnv):
    """PointMaze whose reward follows Eq. 1: 0 on success, -1 otherwise (gymnasium-robotics gives 1 / 0).

    step() calls self.compute_reward, so the step reward and HER's relabelled reward are the same.
    """

    def compute_reward(self, achieved_goal, desired_goal, info):
        return super().compute_reward(achieved_goal, desired_goal, info) - 1.0  # Eq. 1: {0, 1} -> {-1, 0}


def register_paper_mazes() -> None:
    """Register PointMaze-Wall-v3 and PointMaze-S-v3 (episodic, sparse, 500 steps). Idempotent."""
    for env_id, maze_map in PAPER_MAZES.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=PaperPointMazeEnv, max_episode_steps=500,
                         kwargs={"maze_map": maze_map, "continuing_task": False, "reward_type": "sparse"})


# ---------------------------------------------------------------------------------------------------
# 5. Helpers: parameter checks; the run's state for checkpoints (every RNG, numpy as tensors)
# ---------------------------------------------------------------------------------------------------
def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ValueError(msg)


def rng_state(env, rngs, state=None):
    """Every RNG the run draws from (python, numpy, torch, ours, the action space): returned, or set from `state`."""
    gens = {**rngs, "action_space": env.action_space.np_random}
    if state is None:
        return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all(), **{k: g.bit_generator.state for k, g in gens.items()}}
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    torch.cuda.set_rng_state_all(state["cuda"])
    for k, g in gens.items():
        g.bit_generator.state = state[k]


def plain(x):
    """x with the numpy arrays in its dicts, lists and tuples as tensors, sharing their memory: a checkpoint holds
    tensors and plain data only, which is all that torch.load(weights_only=True) reads (numpy reads them back)."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(plain(v) for v in x)
    return torch.from_numpy(x) if isinstance(x, np.ndarray) else x
