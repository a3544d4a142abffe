"""Replay buffers for HiER / HiER+ (Horvath et al., IEEE Access 2024), pure numpy.

Everything the training scripts store or sample lives here:

* ``ReplayBuffer`` -- the standard experience replay buffer B_ser: a preallocated
  circular float32 array per field (obs, act, rew, next_obs, term), sampled uniformly.
* ``PrioritizedReplayBuffer`` -- B_ser with proportional PER (Schaul et al. 2015):
  transition i is drawn with probability P(i) = p_i / sum_k p_k, p_i = (|TD_i| + eps)^alpha,
  kept in a ``SumTree`` so that sampling and updating a batch cost O(batch * log N).
  The bias of non-uniform sampling is corrected by importance-sampling weights
  w_i = (N * P(i))^-beta, normalised by the largest weight of the batch.
* ``Episode`` -- the episode buffer E of Algorithm 1. At episode end it yields the real
  transitions and, for HER (Andrychowicz et al. 2017), k "virtual" copies of every
  transition whose goal is replaced by a goal the agent actually achieved, with the
  reward (and the terminated flag) recomputed by functions the caller passes in.
* ``HighlightBuffer`` -- the highlight experience replay buffer B_hier (Section IV-A):
  a second circular buffer that receives all real transitions of an episode whose
  undiscounted return R exceeds a threshold lambda_j. A share xi of every training batch
  is drawn from it (``sample_mixed``). lambda can be fixed, follow a predefined
  profile (Eq. 2) or an adaptive moving average of recent returns (Eq. 3); xi can be
  fixed or "prioritized" by the TD errors of the two parts of the last batch (Eq. 4).

The module knows nothing about gymnasium or torch: environment knowledge (reward and
termination of relabelled goals) is passed in as vectorised functions, and random
numbers always come from an ``np.random.Generator`` owned by the caller. Each component
checks its own parameters; the errors name the training scripts' flags (``--per-alpha``,
``--hier-xi``, ...: the HighlightBuffer's parameters are the ``--hier-*`` flags).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Callable, NamedTuple

import numpy as np

PROFILES = ("linear", "sqrt", "quad")
HER_STRATEGIES = ("final", "final_valid", "future", "episode")
LAMBDA_MODES = ("fix", "predefined", "ama")
XI_MODES = ("fix", "prioritized")

FIELDS = ("obs", "act", "rew", "next_obs", "term")  # storage arrays of a ReplayBuffer


def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ValueError(msg)


def _check_choice(name: str, value: str, allowed: tuple) -> None:
    _check(value in allowed, f"{name} must be one of {allowed}, got {value!r}")


def profile(frac: float, kind: str = "linear") -> float:
    """Map training progress ``frac`` (clipped to [0, 1]) through a profile.

    Used by the predefined lambda (Eq. 2) and by the predefined E2H-ISE c.
    """
    _check_choice("profile", kind, PROFILES)
    frac = min(max(float(frac), 0.0), 1.0)  # Eq. 2: min(1, t / (T_total * z_sat))
    if kind == "sqrt":
        return math.sqrt(frac)
    if kind == "quad":
        return frac * frac
    return frac


class Window:
    """Sliding window holding the last ``size`` floats (oldest dropped first)."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"window size must be >= 1, got {size}")
        self.size = int(size)
        self._values = deque(maxlen=self.size)

    def append(self, x: float) -> None:
        self._values.append(float(x))

    def mean(self) -> float:
        """Mean of the values in the window, 0.0 when empty."""
        return sum(self._values) / len(self._values) if self._values else 0.0

    def full(self) -> bool:
        return len(self._values) == self.size

    def clear(self) -> None:
        self._values.clear()

    def __len__(self) -> int:
        return len(self._values)

    def state_dict(self) -> dict:
        return {"size": self.size, "values": list(self._values)}

    def load_state_dict(self, d: dict) -> None:
        self._values = deque((float(x) for x in d["values"]), maxlen=self.size)


class Batch(NamedTuple):
    """A training batch; float32 arrays except ``idx`` (int64)."""

    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    next_obs: np.ndarray
    term: np.ndarray
    weights: np.ndarray  # importance-sampling weights (ones when sampling is uniform)
    idx: np.ndarray  # row indices in the buffer the rows came from


class ReplayBuffer:
    """Circular buffer of transitions with preallocated float32 arrays (B_ser).

    Rows [0, size) are filled; ``pos`` is where the next row goes.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        self.obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.act = np.zeros((self.capacity, self.act_dim), np.float32)
        self.rew = np.zeros(self.capacity, np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.term = np.zeros(self.capacity, np.float32)
        self.pos = 0
        self.size = 0

    def add(self, obs, act, rew, next_obs, term) -> np.ndarray:
        """Write a batch of n transitions; return the int64 row indices written.

        If n exceeds the capacity only the last ``capacity`` rows are kept (and returned).
        """
        rew = np.asarray(rew, np.float32).reshape(-1)
        n = len(rew)
        rows = (
            np.asarray(obs, np.float32).reshape(n, self.obs_dim),
            np.asarray(act, np.float32).reshape(n, self.act_dim),
            rew,
            np.asarray(next_obs, np.float32).reshape(n, self.obs_dim),
            np.asarray(term, np.float32).reshape(n),
        )
        keep = min(n, self.capacity)  # older rows of an oversized batch would be overwritten anyway
        idx = (self.pos + (n - keep) + np.arange(keep, dtype=np.int64)) % self.capacity
        for name, values in zip(FIELDS, rows):
            getattr(self, name)[idx] = values[n - keep:]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        return idx

    def _gather(self, idx: np.ndarray, weights: np.ndarray) -> Batch:
        """One gather per field (``take`` is the fastest numpy row gather)."""
        rows = (getattr(self, name).take(idx, axis=0) for name in FIELDS)
        return Batch(*rows, weights.astype(np.float32), idx.astype(np.int64))

    def _check_not_empty(self) -> None:
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")

    def sample(self, n: int, rng: np.random.Generator, beta: float = 1.0) -> Batch:
        """n rows uniformly with replacement; ``beta`` is ignored (no IS correction needed)."""
        self._check_not_empty()
        idx = rng.integers(0, self.size, size=n, dtype=np.int64)
        return self._gather(idx, np.ones(n, np.float32))

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict:
        """Copies of the filled rows plus ``pos``/``size`` (rows >= size are never read)."""
        d = {name: getattr(self, name)[: self.size].copy() for name in FIELDS}
        d.update(capacity=self.capacity, pos=self.pos, size=self.size)
        return d

    def load_state_dict(self, d: dict) -> None:
        if int(d["capacity"]) != self.capacity:
            raise ValueError(f"capacity mismatch: checkpoint {d['capacity']}, buffer {self.capacity}")
        self.pos, self.size = int(d["pos"]), int(d["size"])
        for name in FIELDS:
            array = getattr(self, name)
            array[: self.size] = d[name]
            array[self.size:] = 0


class SumTree:
    """Binary tree whose every node holds the sum of its two children (float64).

    Stored as one flat array: the root is node 1, node i has children 2i and 2i+1,
    and the ``capacity`` leaves (padded to a power of two) start at node ``n_leaves``.
    All operations take whole batches and loop over the tree's levels, not the items.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.depth = max(self.capacity - 1, 0).bit_length()  # number of levels below the root
        self.n_leaves = 1 << self.depth
        self.tree = np.zeros(2 * self.n_leaves, np.float64)

    def update(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Set leaves ``idx`` to ``values`` (for duplicate indices the last write wins)."""
        idx = np.asarray(idx, np.int64).reshape(-1)
        values = np.broadcast_to(np.asarray(values, np.float64), idx.shape)
        # keep the last occurrence of every index: first occurrence in the reversed arrays
        idx, first = np.unique(idx[::-1], return_index=True)
        node = idx + self.n_leaves
        self.tree[node] = values[::-1][first]
        for _ in range(self.depth):  # walk up level by level; duplicate parents get equal sums
            node >>= 1
            left = node + node
            self.tree[node] = self.tree[left] + self.tree[left + 1]

    def total(self) -> float:
        return float(self.tree[1])

    def find(self, u: np.ndarray) -> np.ndarray:
        """Leaf index i with prefix_sum(i) <= u < prefix_sum(i + 1), for every u at once.

        Never returns a zero-value leaf (needs total() > 0): when rounding pushes u past
        a node's sum, the descent keeps to the last non-empty child.
        """
        u = np.maximum(np.asarray(u, np.float64).reshape(-1), 0.0)  # a fresh array
        node = np.ones(len(u), np.int64)
        for _ in range(self.depth):  # in-place ops: this loop is the cost of a PER batch
            child = node + node  # left child
            left_sum = self.tree[child]
            go_right = u >= left_sum
            go_right &= self.tree[child + 1] > 0.0
            u -= left_sum * go_right
            node = child + go_right
        return node - self.n_leaves

    def __getitem__(self, idx) -> np.ndarray:
        return self.tree[np.asarray(idx, np.int64) + self.n_leaves]


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritized experience replay (Schaul et al. 2015) on a sum tree."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, alpha: float = 0.6,
                 eps: float = 1e-6):
        super().__init__(capacity, obs_dim, act_dim)
        _check(0.0 <= alpha <= 1.0, f"--per-alpha must be in [0, 1], got {alpha}")
        _check(eps > 0.0, f"--per-eps must be > 0, got {eps}")
        self.alpha, self.eps = float(alpha), float(eps)
        self.tree = SumTree(self.capacity)
        self.max_priority = 1.0  # new transitions get the largest priority seen so far

    def add(self, obs, act, rew, next_obs, term) -> np.ndarray:
        idx = super().add(obs, act, rew, next_obs, term)
        self.tree.update(idx, self.max_priority)
        return idx

    def sample(self, n: int, rng: np.random.Generator, beta: float = 0.4) -> Batch:
        """Stratified: the priority mass is cut into n equal segments, one draw in each."""
        self._check_not_empty()
        total = self.tree.total()
        segment = total / max(n, 1)
        u = (np.arange(n) + rng.random(n)) * segment
        idx = self.tree.find(u)
        prob = self.tree[idx] / total  # P(i) = p_i / sum_k p_k
        weights = (self.size * prob) ** (-beta)  # IS weights, normalised by the batch max
        if n > 0:
            weights /= weights.max()
        return self._gather(idx, weights)

    def update_priorities(self, idx: np.ndarray, td_abs: np.ndarray) -> None:
        """p_i = (|TD_i| + eps)^alpha for the rows ``idx``."""
        priority = (np.abs(np.asarray(td_abs, np.float64)).reshape(-1) + self.eps) ** self.alpha
        self.tree.update(idx, priority)
        if priority.size:
            self.max_priority = max(self.max_priority, float(priority.max()))

    def state_dict(self) -> dict:
        d = super().state_dict()
        d.update(priorities=self.tree[np.arange(self.size)], max_priority=self.max_priority)
        return d

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.tree = SumTree(self.capacity)  # rebuilt from the leaves: same sums, same tree
        self.tree.update(np.arange(self.size), d["priorities"])
        self.max_priority = float(d["max_priority"])


class Episode:
    """Episode buffer E of Algorithm 1 for one goal-conditioned env (dict observations).

    ``obs_dim`` is the size of the ``observation`` entry alone; the agent's input is
    concat(observation, desired_goal).
    """

    _KEYS = ("observation", "achieved_goal", "desired_goal", "action", "reward",
             "next_observation", "next_achieved_goal", "terminated")

    def __init__(self, max_len: int, obs_dim: int, goal_dim: int, act_dim: int):
        self.max_len = int(max_len)
        dims = {"observation": obs_dim, "achieved_goal": goal_dim, "desired_goal": goal_dim,
                "action": act_dim, "next_observation": obs_dim, "next_achieved_goal": goal_dim}
        for key in self._KEYS:
            shape = (self.max_len, dims[key]) if key in dims else (self.max_len,)
            setattr(self, key, np.zeros(shape, np.float32))
        self.n = 0

    def add(self, observation, achieved_goal, desired_goal, action, reward, next_observation,
            next_achieved_goal, terminated) -> None:
        if self.n == self.max_len:
            raise IndexError(f"episode buffer is full (max_len={self.max_len})")
        values = (observation, achieved_goal, desired_goal, action, reward, next_observation,
                  next_achieved_goal, terminated)
        for key, value in zip(self._KEYS, values):
            getattr(self, key)[self.n] = value
        self.n += 1

    def clear(self) -> None:
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def her_eligible(self, truncated: bool, only_truncated: bool = True, min_move: float = 0.01) -> bool:
        """Whether HER relabels this episode (the authors' protocol): with ``only_truncated``,
        only an episode that ended by the time limit (``truncated``), not a terminated (successful) one; and
        only if the achieved goal moved more than ``min_move`` in the x-y plane between the observations of
        the first and the last step (as the authors compare them; ``min_move`` 0: no state check)."""
        if self.n == 0 or (only_truncated and not truncated):
            return False
        xy = self.achieved_goal[[0, self.n - 1], :2]
        return min_move == 0 or bool(np.linalg.norm(xy[1] - xy[0]) > min_move)

    @property
    def ret(self) -> float:
        """Undiscounted return R = sum of the rewards, compared with lambda by HiER."""
        return float(self.reward[: self.n].sum(dtype=np.float64))

    def transitions(self) -> tuple:
        """Real transitions (obs, act, rew, next_obs, term) with the episode's own goal."""
        T = self.n
        goal = self.desired_goal[:T]
        return (np.concatenate([self.observation[:T], goal], axis=1), self.action[:T].copy(),
                self.reward[:T].copy(), np.concatenate([self.next_observation[:T], goal], axis=1),
                self.terminated[:T].copy())

    def her_transitions(self, strategy: str, k: int, rng: np.random.Generator,
                        compute_reward: Callable, compute_terminated: Callable,
                        off_table: Callable | None = None) -> tuple:
        """HER (Alg. 1 line 14): k virtual transitions per real one, in step order.

        The new goal of step t is a next_achieved_goal of the same episode: the last
        step's ("final"), one of steps t..T-1 ("future"), or any step ("episode").
        "final_valid" (the authors' FetchSlide rows) takes the first step whose achieved goal
        ``off_table(achieved)`` flags (the object fell off the table), else the last step.
        ``compute_reward(achieved, goal)`` and ``compute_terminated(achieved, goal)`` are
        vectorised over rows and give the relabelled reward and terminated flag.
        """
        _check_choice("HER strategy", strategy, HER_STRATEGIES)
        if strategy == "final_valid" and off_table is None:
            raise ValueError("HER strategy 'final_valid' needs off_table, the test of an object off the table")
        T = self.n
        t = np.repeat(np.arange(T, dtype=np.int64), k)  # k copies of every step
        if strategy == "final":
            goal_t = np.full(len(t), T - 1, np.int64)
        elif strategy == "final_valid":
            off = np.asarray(off_table(self.next_achieved_goal[:T]), bool)
            goal_t = np.full(len(t), np.argmax(off) if off.any() else T - 1, np.int64)
        elif strategy == "future":
            goal_t = rng.integers(t, T) if len(t) else t  # uniform in [t, T-1]
        else:
            goal_t = rng.integers(0, T, size=len(t)) if len(t) else t
        goal = self.next_achieved_goal[goal_t]
        achieved = self.next_achieved_goal[t]
        rew = np.asarray(compute_reward(achieved, goal), np.float32).reshape(len(t))
        term = np.asarray(compute_terminated(achieved, goal), np.float32).reshape(len(t))
        return (np.concatenate([self.observation[t], goal], axis=1), self.action[t], rew,
                np.concatenate([self.next_observation[t], goal], axis=1), term)

    def state_dict(self) -> dict:
        d = {key: getattr(self, key)[: self.n].copy() for key in self._KEYS}
        d["n"] = self.n
        return d

    def load_state_dict(self, d: dict) -> None:
        self.n = int(d["n"])
        for key in self._KEYS:
            getattr(self, key)[: self.n] = d[key]


class HighlightBuffer(ReplayBuffer):
    """Highlight experience replay buffer B_hier (Section IV-A).

    ``store_episode`` keeps an episode's real transitions iff its return R > lambda_j;
    ``n_hier`` says how many rows of a batch come from here (xi * batch size).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, *, total_timesteps: int,
                 lambda_mode: str = "predefined", lambda_fix: float = -20.0,
                 lambda_start: float = -50.0, lambda_end: float = -10.0,
                 lambda_z_sat: float = 0.8, lambda_profile: str = "linear",
                 ama_lambda0: float = -50.0, ama_lambda_max: float = -10.0, ama_m: float = 10.0,
                 ama_w: int = 20, xi_mode: str = "fix", xi: float = 0.5, xi_alpha: float = 0.95,
                 xi_min: float = 0.1, xi_max: float = 0.9):
        super().__init__(capacity, obs_dim, act_dim)
        _check_choice("--hier-lambda-mode", lambda_mode, LAMBDA_MODES)
        _check_choice("--hier-lambda-profile", lambda_profile, PROFILES)
        _check_choice("--hier-xi-mode", xi_mode, XI_MODES)
        for flag, value in (("--hier-xi", xi), ("--hier-xi-alpha", xi_alpha), ("--hier-xi-min", xi_min),
                            ("--hier-xi-max", xi_max)):
            _check(0.0 <= value <= 1.0, f"{flag} must be in [0, 1], got {value}")
        _check(xi_min <= xi_max, f"--hier-xi-min must be <= --hier-xi-max, got {xi_min} > {xi_max}")
        _check(0.0 < lambda_z_sat <= 1.0, f"--hier-lambda-z-sat must be in (0, 1], got {lambda_z_sat}")
        _check(ama_w >= 1, f"--hier-ama-w must be >= 1, got {ama_w}")
        self.total_timesteps = int(total_timesteps)
        self.lambda_mode, self.lambda_fix = lambda_mode, float(lambda_fix)
        self.lambda_start, self.lambda_end = float(lambda_start), float(lambda_end)
        self.lambda_z_sat, self.lambda_profile = float(lambda_z_sat), lambda_profile
        self.ama_lambda0, self.ama_lambda_max = float(ama_lambda0), float(ama_lambda_max)
        self.ama_m = float(ama_m)
        self.returns = Window(ama_w)  # Eq. 3: R_{j-1}, ..., R_{j-w} of the previous training episodes (ama only)
        self.xi_mode, self.xi_alpha = xi_mode, float(xi_alpha)
        self.xi_min, self.xi_max = float(xi_min), float(xi_max)
        self.xi = float(xi)
        self.lam = self.update_lambda(0)
        self.offered = 0  # episodes offered to store_episode (for the logs: the share admitted)
        self.admitted = 0  # of them, the episodes stored

    def update_lambda(self, global_step: int) -> float:
        """Alg. 1 line 15: lambda_j from the timestep (Eq. 2) or the past returns (Eq. 3)."""
        if self.lambda_mode == "fix":
            self.lam = self.lambda_fix  # lambda_j = Z_lambda
        elif self.lambda_mode == "predefined":
            horizon = self.total_timesteps * self.lambda_z_sat
            frac = global_step / horizon if horizon > 0 else 1.0
            # Eq. 2: predefined lambda, saturating at t = z_sat * T_total
            self.lam = self.lambda_start + (self.lambda_end - self.lambda_start) * profile(
                frac, self.lambda_profile)
        elif self.returns.full():
            # Eq. 3: ama lambda once j > w
            self.lam = min(self.ama_lambda_max, self.ama_m + self.returns.mean())
        else:
            self.lam = self.ama_lambda0  # Eq. 3: lambda_0 while j <= w
        return self.lam

    def store_episode(self, transitions: tuple, R: float, global_step: int, training: bool = True) -> bool:
        """Alg. 1 lines 15-18: store the episode iff R > lambda_j; return whether stored. An evaluation episode
        (``training=False``, offered with --hier-include-eval) may be stored but is not one of Eq. 3's episodes j."""
        stored = R > self.update_lambda(global_step)  # strictly greater
        self.offered += 1
        if stored:
            self.add(*transitions)
            self.admitted += 1
        if training and self.lambda_mode == "ama":  # Eq. 3's window: every training episode's R, admitted or not
            self.returns.append(R)
        return bool(stored)

    def n_hier(self, batch_size: int) -> int:
        """Rows of a batch drawn from B_hier (Alg. 1 lines 2 and 30): int(xi * n) as the authors; 0 while empty."""
        return int(self.xi * batch_size) if self.size > 0 else 0

    def update_xi(self, td_ser_mean: float, td_hier_mean: float) -> float:
        """Alg. 1 line 29: prioritized xi from the mean |TD| of each part of the last batch."""
        if self.xi_mode == "prioritized":
            hier = float(td_hier_mean) ** self.xi_alpha
            ser = float(td_ser_mean) ** self.xi_alpha
            # Eq. 4: prioritized xi (0/0, both parts fit perfectly, counts as equal losses)
            xi = hier / (hier + ser) if hier + ser > 0 else 0.5
            self.xi = min(max(xi, self.xi_min), self.xi_max)
        return self.xi

    def state_dict(self) -> dict:
        d = super().state_dict()
        d.update(lam=self.lam, xi=self.xi, returns=self.returns.state_dict(), offered=self.offered,
                 admitted=self.admitted)
        return d

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.lam, self.xi = float(d["lam"]), float(d["xi"])
        self.returns.load_state_dict(d["returns"])
        self.offered, self.admitted = int(d["offered"]), int(d["admitted"])


def sample_mixed(b_ser: ReplayBuffer, b_hier: HighlightBuffer | None, batch_size: int,
                 rng: np.random.Generator, beta: float) -> tuple[Batch, int]:
    """Alg. 1 lines 24-26: D = D_ser + D_hier, the B_ser rows first.

    The B_ser rows carry its IS weights (ones unless PER), the B_hier rows weight one
    (the paper does not scale their gradients). Returns (batch, n_ser).
    """
    n_hier = b_hier.n_hier(batch_size) if b_hier is not None else 0
    n_ser = batch_size - n_hier
    d_ser = b_ser.sample(n_ser, rng, beta)
    if n_hier == 0:
        return d_ser, n_ser
    d_hier = b_hier.sample(n_hier, rng)
    return Batch(*(np.concatenate([a, b]) for a, b in zip(d_ser, d_hier))), n_ser


def update_priorities(b_ser: ReplayBuffer, b_hier: HighlightBuffer | None, batch: Batch, n_ser: int,
                      td_abs: np.ndarray) -> None:
    """Alg. 1 lines 28-30 after an update on ``batch`` (B_ser rows first, then n - n_ser B_hier rows) with
    per-row |TD| ``td_abs``: PER re-prioritises only the B_ser part; the prioritized xi follows Eq. 4."""
    if isinstance(b_ser, PrioritizedReplayBuffer):
        b_ser.update_priorities(batch.idx[:n_ser], td_abs[:n_ser])
    if b_hier is not None and n_ser < len(td_abs):
        b_hier.update_xi(float(td_abs[:n_ser].mean()) if n_ser else 0.0, float(td_abs[n_ser:].mean()))
