"""Tests for buffers.py: storage, PER, HER relabelling and the HiER lambda / xi rules."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from buffers import (  # noqa: E402
    HER_STRATEGIES,
    LAMBDA_MODES,
    PROFILES,
    XI_MODES,
    Batch,
    Episode,
    HighlightBuffer,
    PrioritizedReplayBuffer,
    ReplayBuffer,
    SumTree,
    Window,
    profile,
    sample_mixed,
    update_priorities,
)


def rows(start, n, obs_dim=3, act_dim=2):
    """n transitions whose every field encodes the row number (start, start+1, ...)."""
    i = np.arange(start, start + n, dtype=np.float32)
    return (np.repeat(i[:, None], obs_dim, 1), np.repeat(-i[:, None], act_dim, 1), i * 10,
            np.repeat(i[:, None] + 0.5, obs_dim, 1), (i % 2 == 0).astype(np.float32))


def chi_square(counts, probs):
    expected = probs * counts.sum()
    return float(((counts - expected) ** 2 / expected).sum())


def chi_square_ok(counts, probs):
    dof = len(counts) - 1  # mean dof, std sqrt(2 dof): allow 6 standard deviations
    return chi_square(counts, probs) < dof + 6 * math.sqrt(2 * dof)


def assert_names_allowed(excinfo, allowed):
    for value in allowed:
        assert value in str(excinfo.value)


# ---------------------------------------------------------------- ReplayBuffer

def test_add_wraps_around_and_returns_indices():
    buf = ReplayBuffer(5, 3, 2)
    np.testing.assert_array_equal(buf.add(*rows(0, 3)), [0, 1, 2])
    idx = buf.add(*rows(3, 4))
    assert idx.dtype == np.int64
    np.testing.assert_array_equal(idx, [3, 4, 0, 1])
    assert (buf.pos, buf.size, len(buf)) == (2, 5, 5)
    np.testing.assert_array_equal(buf.obs[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.next_obs[:, 0], [5.5, 6.5, 2.5, 3.5, 4.5])
    np.testing.assert_array_equal(buf.act[:, 0], [-5, -6, -2, -3, -4])
    np.testing.assert_array_equal(buf.rew, [50, 60, 20, 30, 40])
    np.testing.assert_array_equal(buf.term, [0, 1, 1, 0, 1])


def test_add_more_than_capacity_keeps_last_rows_like_single_adds():
    big, single = ReplayBuffer(4, 3, 2), ReplayBuffer(4, 3, 2)
    big.add(*rows(0, 1))
    single.add(*rows(0, 1))
    idx = big.add(*rows(1, 10))
    for i in range(1, 11):
        single.add(*rows(i, 1))
    np.testing.assert_array_equal(idx, [3, 0, 1, 2])  # where rows 7, 8, 9, 10 went
    assert (big.pos, big.size) == (single.pos, single.size) == (3, 4)
    for name in ("obs", "act", "rew", "next_obs", "term"):
        np.testing.assert_array_equal(getattr(big, name), getattr(single, name))
    assert sorted(big.obs[:, 0]) == [7, 8, 9, 10]


def test_uniform_sample_returns_stored_consistent_rows():
    buf = ReplayBuffer(100, 3, 2)
    buf.add(*rows(0, 60))
    batch = buf.sample(5000, np.random.default_rng(0))
    assert isinstance(batch, Batch)
    assert batch.obs.shape == (5000, 3) and batch.act.shape == (5000, 2) and batch.rew.shape == (5000,)
    for a in (batch.obs, batch.act, batch.rew, batch.next_obs, batch.term, batch.weights):
        assert a.dtype == np.float32
    assert batch.idx.dtype == np.int64
    assert batch.idx.min() >= 0 and batch.idx.max() < 60  # never the unfilled part
    np.testing.assert_array_equal(batch.obs[:, 0], batch.idx)
    np.testing.assert_array_equal(batch.next_obs, batch.obs + 0.5)
    np.testing.assert_array_equal(batch.act[:, 0], -batch.obs[:, 0])
    np.testing.assert_array_equal(batch.rew, batch.obs[:, 0] * 10)
    np.testing.assert_array_equal(batch.weights, 1.0)
    counts = np.bincount(batch.idx, minlength=60)
    assert chi_square_ok(counts, np.full(60, 1 / 60))


def test_sampling_uses_the_given_generator_only():
    buf = PrioritizedReplayBuffer(50, 3, 2)
    buf.add(*rows(0, 50))
    buf.update_priorities(np.arange(50), np.linspace(0, 5, 50))
    a = buf.sample(32, np.random.default_rng(7))
    np.random.seed(123)  # the global RNG must not matter
    b = buf.sample(32, np.random.default_rng(7))
    np.testing.assert_array_equal(a.idx, b.idx)


def test_sample_from_empty_buffer_raises():
    with pytest.raises(ValueError):
        ReplayBuffer(10, 3, 2).sample(4, np.random.default_rng(0))
    with pytest.raises(ValueError):
        PrioritizedReplayBuffer(10, 3, 2).sample(4, np.random.default_rng(0))


# ---------------------------------------------------------------- SumTree

def test_sum_tree_total_and_prefix_search():
    values = np.array([1.0, 0.0, 2.0, 3.0, 0.0, 4.0, 0.5])  # capacity 7: padded to 8 leaves
    tree = SumTree(7)
    tree.update(np.arange(7), values)
    assert tree.total() == pytest.approx(10.5)
    np.testing.assert_array_equal(tree[np.arange(7)], values)
    u = np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99, 10.0, 10.49])
    np.testing.assert_array_equal(tree.find(u), [0, 0, 2, 2, 3, 3, 5, 5, 6, 6])


def test_sum_tree_never_returns_empty_or_unfilled_leaf():
    tree = SumTree(1000)  # only the first 10 leaves filled, odd ones zero
    values = np.where(np.arange(10) % 2 == 0, 1.0, 0.0) * 0.1
    tree.update(np.arange(10), values)
    total = tree.total()
    u = np.concatenate([np.linspace(0, total, 1001), [total, total * (1 + 1e-9), total + 1, -1.0]])
    leaves = tree.find(u)
    assert leaves.max() < 10
    assert np.all(tree[leaves] > 0)


def test_sum_tree_sampling_frequencies_match_priorities():
    rng = np.random.default_rng(1)
    values = rng.uniform(0.1, 5.0, size=37)
    tree = SumTree(37)
    tree.update(np.arange(37), values)
    leaves = tree.find(rng.random(200_000) * tree.total())
    counts = np.bincount(leaves, minlength=37)
    assert chi_square_ok(counts, values / values.sum())


def test_sum_tree_update_with_duplicates_last_write_wins():
    tree = SumTree(6)
    tree.update(np.arange(6), np.ones(6))
    tree.update(np.array([2, 4, 2, 2, 4]), np.array([7.0, 1.5, 5.0, 3.0, 2.5]))
    np.testing.assert_array_equal(tree[np.arange(6)], [1, 1, 3, 1, 2.5, 1])
    assert tree.total() == pytest.approx(9.5)


def test_sum_tree_capacity_one():
    tree = SumTree(1)
    tree.update(np.array([0]), np.array([2.0]))
    assert tree.total() == 2.0
    np.testing.assert_array_equal(tree.find(np.array([0.0, 1.9])), [0, 0])


# ---------------------------------------------------------------- PER

def test_per_new_rows_get_max_priority():
    buf = PrioritizedReplayBuffer(10, 3, 2, alpha=0.5, eps=1e-6)
    buf.add(*rows(0, 3))
    np.testing.assert_array_equal(buf.tree[np.arange(3)], 1.0)  # starts at 1.0
    buf.update_priorities(np.array([0, 1]), np.array([9.0, 0.25]))
    assert buf.max_priority == pytest.approx((9.0 + 1e-6) ** 0.5)
    idx = buf.add(*rows(3, 2))
    np.testing.assert_allclose(buf.tree[idx], (9.0 + 1e-6) ** 0.5)
    assert buf.tree[np.array([1])][0] == pytest.approx((0.25 + 1e-6) ** 0.5)
    buf.update_priorities(np.array([0]), np.array([0.0]))  # lowering does not lower the max
    assert buf.max_priority == pytest.approx(3.0, rel=1e-6)


def test_per_update_priorities_with_duplicates():
    buf = PrioritizedReplayBuffer(10, 3, 2, alpha=0.6)
    buf.add(*rows(0, 4))
    buf.update_priorities(np.array([1, 1, 3]), np.array([2.0, -4.0, 0.5]))  # last wins, |td|
    expected = [1.0, (4.0 + 1e-6) ** 0.6, 1.0, (0.5 + 1e-6) ** 0.6]
    np.testing.assert_allclose(buf.tree[np.arange(4)], expected)
    assert buf.tree.total() == pytest.approx(sum(expected))


def test_per_stratified_frequencies_proportional_to_p_alpha():
    alpha = 0.6
    buf = PrioritizedReplayBuffer(16, 3, 2, alpha=alpha)
    buf.add(*rows(0, 12))
    td = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 0.2, 0.05, 4.0, 1.5])
    buf.update_priorities(np.arange(12), td)
    rng = np.random.default_rng(2)
    counts = np.zeros(12)
    for _ in range(1000):
        counts += np.bincount(buf.sample(128, rng).idx, minlength=12)
    p = (td + 1e-6) ** alpha
    assert chi_square_ok(counts, p / p.sum())


def test_per_sampling_is_stratified():
    buf = PrioritizedReplayBuffer(64, 3, 2)
    buf.add(*rows(0, 64))  # all at priority 1: each of 64 segments holds exactly one row
    batch = buf.sample(64, np.random.default_rng(3))
    np.testing.assert_array_equal(batch.idx, np.arange(64))


def test_per_importance_weights_match_hand_computation():
    alpha, beta = 0.7, 0.4
    buf = PrioritizedReplayBuffer(8, 3, 2, alpha=alpha, eps=0.01)
    buf.add(*rows(0, 5))
    td = np.array([0.5, 2.0, 0.0, 1.0, 3.0])
    buf.update_priorities(np.arange(5), td)
    batch = buf.sample(200, np.random.default_rng(4), beta=beta)
    p = (td + 0.01) ** alpha
    prob = p[batch.idx] / p.sum()
    w = (5 * prob) ** -beta
    np.testing.assert_allclose(batch.weights, w / w.max(), rtol=1e-6)
    assert batch.weights.max() == 1.0
    assert batch.weights.min() < 1.0
    np.testing.assert_array_equal(batch.obs[:, 0], batch.idx)  # rows match their indices
    np.testing.assert_array_equal(buf.sample(50, np.random.default_rng(5), beta=0.0).weights, 1.0)


# ---------------------------------------------------------------- Episode / HER

OBS, GOAL, ACT = 2, 2, 1


def make_episode(T=6, terminal_last=False):
    """Step t: observation [t, t], next_observation [t+1, t+1], next_achieved_goal [t, -t]."""
    ep = Episode(10, OBS, GOAL, ACT)
    for t in range(T):
        ep.add(observation=[t, t], achieved_goal=[t - 1, 1 - t], desired_goal=[100, 100],
               action=[0.1 * t], reward=-1.0, next_observation=[t + 1, t + 1],
               next_achieved_goal=[t, -t], terminated=float(terminal_last and t == T - 1))
    return ep


def compute_reward(achieved, goal):
    assert achieved.ndim == 2 and goal.ndim == 2  # vectorised call
    return -(np.linalg.norm(achieved - goal, axis=-1) > 0.05).astype(np.float32)


def compute_terminated(achieved, goal):
    return np.linalg.norm(achieved - goal, axis=-1) <= 0.05


def goal_steps(obs):
    """Recover the step whose next_achieved_goal was used as goal: goal = [s, -s]."""
    return obs[:, OBS].astype(int)


def test_episode_real_transitions_and_return():
    ep = make_episode(T=4, terminal_last=True)
    assert len(ep) == 4 and ep.ret == -4.0
    obs, act, rew, next_obs, term = ep.transitions()
    np.testing.assert_array_equal(obs, [[t, t, 100, 100] for t in range(4)])
    np.testing.assert_array_equal(next_obs, [[t + 1, t + 1, 100, 100] for t in range(4)])
    np.testing.assert_allclose(act[:, 0], [0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(rew, -1.0)
    np.testing.assert_array_equal(term, [0, 0, 0, 1])
    ep.clear()
    assert len(ep) == 0 and ep.ret == 0.0


def test_episode_overflow_raises():
    ep = make_episode(T=10)
    with pytest.raises(IndexError):
        ep.add([0, 0], [0, 0], [0, 0], [0], 0.0, [0, 0], [0, 0], 0.0)


def test_her_final_uses_last_achieved_goal():
    ep = make_episode(T=6)
    obs, act, rew, next_obs, term = ep.her_transitions(
        "final", 3, np.random.default_rng(0), compute_reward, compute_terminated)
    assert obs.shape == (18, 4) and act.shape == (18, 1) and rew.shape == (18,)
    steps = np.repeat(np.arange(6), 3)
    np.testing.assert_array_equal(obs[:, :OBS], np.repeat(steps[:, None], OBS, 1))
    np.testing.assert_array_equal(next_obs[:, :OBS], obs[:, :OBS] + 1)
    np.testing.assert_array_equal(obs[:, OBS:], np.tile([5, -5], (18, 1)))
    np.testing.assert_array_equal(next_obs[:, OBS:], obs[:, OBS:])
    np.testing.assert_allclose(act[:, 0], 0.1 * steps, rtol=1e-6)
    np.testing.assert_array_equal(rew, np.where(steps == 5, 0.0, -1.0))  # only the last step succeeds
    np.testing.assert_array_equal(term, (steps == 5).astype(np.float32))
    assert rew.dtype == np.float32 and term.dtype == np.float32


def test_her_future_goals_come_from_t_or_later():
    T, k = 6, 4
    ep = make_episode(T=T)
    rng = np.random.default_rng(1)
    seen = {t: set() for t in range(T)}
    for _ in range(50):
        obs, _, rew, _, term = ep.her_transitions("future", k, rng, compute_reward, compute_terminated)
        steps, goals = obs[:, 0].astype(int), goal_steps(obs)
        assert np.all(goals >= steps) and np.all(goals <= T - 1)
        np.testing.assert_array_equal(rew, np.where(goals == steps, 0.0, -1.0))
        np.testing.assert_array_equal(term, goals == steps)
        for s, g in zip(steps, goals):
            seen[s].add(g)
    for t in range(T):
        assert seen[t] == set(range(t, T))  # every future step is reachable


def test_her_episode_goals_come_from_the_whole_episode():
    T, k = 5, 2
    ep = make_episode(T=T)
    rng = np.random.default_rng(2)
    seen = {t: set() for t in range(T)}
    for _ in range(60):
        obs, _, rew, _, term = ep.her_transitions("episode", k, rng, compute_reward, compute_terminated)
        assert obs.shape == (T * k, 4)
        steps, goals = obs[:, 0].astype(int), goal_steps(obs)
        np.testing.assert_array_equal(rew, compute_reward(ep.next_achieved_goal[steps], obs[:, OBS:]))
        for s, g in zip(steps, goals):
            seen[s].add(g)
    for t in range(T):
        assert seen[t] == set(range(T))  # past goals too


def test_her_terminated_is_recomputed_not_copied():
    ep = make_episode(T=4, terminal_last=True)  # real episode: last step terminal
    never = lambda achieved, goal: np.zeros(len(achieved))  # noqa: E731  (env without termination)
    _, _, rew, _, term = ep.her_transitions("final", 1, np.random.default_rng(0), compute_reward, never)
    np.testing.assert_array_equal(term, 0.0)
    np.testing.assert_array_equal(rew, [-1, -1, -1, 0])


def test_her_bad_strategy_names_allowed_values():
    with pytest.raises(ValueError) as excinfo:
        make_episode().her_transitions("futur", 4, np.random.default_rng(0), compute_reward,
                                       compute_terminated)
    assert_names_allowed(excinfo, HER_STRATEGIES)


def object_path_episode(path, final):
    """An episode whose step t starts with the object (achieved goal, 3-D) at path[t] and ends at the next one."""
    ep = Episode(10, OBS, 3, ACT)
    for t, ag in enumerate(path):
        ep.add(observation=[0, 0], achieved_goal=ag, desired_goal=[1, 1, 1], action=[0.0], reward=-1.0,
               next_observation=[0, 0], next_achieved_goal=(path + [final])[t + 1], terminated=0.0)
    return ep


def test_her_final_valid_takes_the_step_the_object_fell_off():
    """final_valid (the authors' FetchSlide rows): the goal is the achieved goal of the first step below the table's
    edge (z < 0.35 here), for every step and copy; with the object on the table throughout, the last step's (final)."""
    off_table = lambda achieved: achieved[:, 2] < 0.35  # noqa: E731
    path = [[0.0, 0, 0.42], [0.1, 0, 0.42], [0.2, 0, 0.40], [0.3, 0, 0.30]]
    fell = object_path_episode(path, final=[0.3, 0, 0.05])  # next achieved goals: z 0.42, 0.40, 0.30, 0.05
    obs, _, rew, _, _ = fell.her_transitions("final_valid", 2, np.random.default_rng(0), compute_reward,
                                             compute_terminated, off_table)
    np.testing.assert_array_equal(obs[:, OBS:], np.tile([0.3, 0, 0.30], (8, 1)).astype(np.float32))  # step 2's
    np.testing.assert_array_equal(rew, [-1, -1, -1, -1, 0, 0, -1, -1])  # step 2 reaches it; step 3 moves on
    on_table = object_path_episode(path[:3], final=[0.25, 0, 0.42])
    rows = [on_table.her_transitions(strategy, 2, np.random.default_rng(0), compute_reward, compute_terminated,
                                     off_table) for strategy in ("final_valid", "final")]
    for a, b in zip(*rows):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="final_valid.*off_table"):
        fell.her_transitions("final_valid", 2, np.random.default_rng(0), compute_reward, compute_terminated)


def test_her_only_truncated_episodes():
    """Authors' protocol: an episode that terminated (a success) gets no virtual transitions."""
    ep = object_path_episode([[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]], final=[0.1, 0, 0])
    assert ep.her_eligible(truncated=True)
    assert not ep.her_eligible(truncated=False)
    assert ep.her_eligible(truncated=False, only_truncated=False)
    assert not Episode(10, OBS, 3, ACT).her_eligible(truncated=True)  # nothing to relabel


def test_her_state_check_object_moved_in_xy():
    """Authors' protocol: relabel only if the achieved goal moved > min_move in x-y, first vs last step's obs."""
    def moved(path, final, min_move=0.01):
        return object_path_episode(path, final).her_eligible(True, min_move=min_move)

    still = [[0.1, 0.2, 0.02]] * 4
    assert not moved(still, final=[0.1, 0.2, 0.02])  # an untouched object
    assert moved(still, final=[0.1, 0.2, 0.02], min_move=0)  # 0: every episode
    assert moved(still[:3] + [[0.108, 0.208, 0.02]], final=[0.3, 0.3, 0.02])  # 0.0113 in x-y
    assert not moved(still[:3] + [[0.106, 0.206, 0.02]], final=[0.3, 0.3, 0.02])  # 0.0085 in x-y
    assert not moved(still[:3] + [[0.1, 0.2, 0.5]], final=[0.1, 0.2, 0.5])  # lifted only: z does not count
    assert not moved(still, final=[0.5, 0.5, 0.02])  # a move in the last step only: the authors' test misses it


def test_episode_state_dict_round_trip_mid_episode():
    ep = make_episode(T=3)
    state = ep.state_dict()
    ep.add([9, 9], [9, 9], [9, 9], [9], 5.0, [9, 9], [9, 9], 1.0)  # later change must not leak
    other = Episode(10, OBS, GOAL, ACT)
    other.load_state_dict(state)
    assert len(other) == 3 and other.ret == -3.0
    for a, b in zip(other.transitions(), make_episode(T=3).transitions()):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- profile / Window

def test_profile_values_and_clipping():
    assert profile(0.25) == 0.25
    assert profile(0.25, "sqrt") == 0.5
    assert profile(0.5, "quad") == 0.25
    assert profile(1.7, "linear") == 1.0 and profile(-0.3, "sqrt") == 0.0
    with pytest.raises(ValueError) as excinfo:
        profile(0.5, "cubic")
    assert_names_allowed(excinfo, PROFILES)


def test_window():
    win = Window(3)
    assert win.mean() == 0.0 and not win.full() and len(win) == 0
    for x in (1.0, 2.0, 3.0, 10.0):
        win.append(x)
    assert win.full() and len(win) == 3 and win.mean() == pytest.approx(5.0)
    other = Window(3)
    other.load_state_dict(win.state_dict())
    assert other.mean() == pytest.approx(5.0) and other.full()
    win.clear()
    assert len(win) == 0 and other.full()


# ---------------------------------------------------------------- HighlightBuffer: lambda

def hier(obs_dim=OBS + GOAL, act_dim=ACT, **kwargs):
    kwargs.setdefault("total_timesteps", 1000)
    return HighlightBuffer(100, obs_dim, act_dim, **kwargs)


def test_lambda_fix_is_constant():
    buf = hier(lambda_mode="fix", lambda_fix=-20.0)
    assert [buf.update_lambda(t) for t in (0, 500, 10_000)] == [-20.0, -20.0, -20.0]
    assert buf.lam == -20.0


@pytest.mark.parametrize("kind, expected", [
    ("linear", [-50.0, -40.0, -30.0, -10.0, -10.0]),
    ("sqrt", [-50.0, -30.0, -50 + 40 * math.sqrt(0.5), -10.0, -10.0]),
    ("quad", [-50.0, -47.5, -40.0, -10.0, -10.0]),
])
def test_lambda_predefined_profiles_saturate_at_z_sat(kind, expected):
    buf = hier(lambda_mode="predefined", lambda_start=-50, lambda_end=-10, lambda_z_sat=0.8,
               lambda_profile=kind)
    assert buf.lam == -50.0  # initial lambda = start
    got = [buf.update_lambda(t) for t in (0, 200, 400, 800, 1000)]  # saturates at 0.8 * 1000
    np.testing.assert_allclose(got, expected)
    assert buf.lam == -10.0


def test_lambda_ama_matches_hand_computed_sequence():
    buf = hier(lambda_mode="ama", ama_lambda0=-50, ama_lambda_max=-10, ama_m=10, ama_w=3)
    ep = make_episode(T=2)
    returns = [-50, -40, -45, -30, -5, -20, 0]
    expected_lam = [-50, -50, -50, 10 - 45, 10 - 115 / 3, 10 - 80 / 3, -10]  # last: min(-10, 10-55/3)
    expected_stored = [False, True, True, True, True, False, True]
    lams, stored = [], []
    for j, R in enumerate(returns):
        stored.append(buf.store_episode(ep.transitions(), R, global_step=100 * j))
        lams.append(buf.lam)
    np.testing.assert_allclose(lams, expected_lam)
    assert stored == expected_stored
    assert len(buf) == 2 * sum(expected_stored)


def test_lambda_ama_window_holds_training_returns_only():
    """Eq. 3 averages the returns of the previous episodes j of training: an evaluation episode offered to B_hier
    (--hier-include-eval) may be stored, but its return does not enter the window."""
    buf = hier(lambda_mode="ama", ama_lambda0=-50, ama_lambda_max=-10, ama_m=10, ama_w=2)
    ep = make_episode(T=2)
    assert buf.store_episode(ep.transitions(), -40.0, 0, training=False) is True  # eval: stored, not in the window
    for R in (-45.0, -35.0):
        buf.store_episode(ep.transitions(), R, 0)
    assert buf.store_episode(ep.transitions(), -5.0, 0, training=False) is True
    assert buf.returns.state_dict()["values"] == [-45.0, -35.0]
    assert buf.lam == 10 - 40.0  # M + the mean of the two training returns
    assert buf.offered == 4 and len(buf) == 2 * 4


def test_store_episode_requires_strictly_greater_return():
    buf = hier(lambda_mode="fix", lambda_fix=-20.0)
    ep = make_episode(T=3)
    assert buf.store_episode(ep.transitions(), -20.0, 0) is False
    assert len(buf) == 0
    assert buf.store_episode(ep.transitions(), -19.5, 0) is True
    assert len(buf) == 3
    np.testing.assert_array_equal(buf.obs[:3], ep.transitions()[0])


# ---------------------------------------------------------------- HighlightBuffer: xi

def test_xi_fix_is_constant_and_n_hier_zero_while_empty():
    buf = hier(xi_mode="fix", xi=0.3)
    assert buf.n_hier(256) == 0
    buf.add(*rows(0, 1, OBS + GOAL, ACT))
    assert buf.n_hier(256) == 76  # int(0.3 * 256 = 76.8), as the authors' int(xi * n)
    assert buf.update_xi(1.0, 100.0) == 0.3 and buf.xi == 0.3
    assert buf.n_hier(256) == 76


def test_xi_prioritized_eq4_with_clipping():
    buf = hier(xi_mode="prioritized", xi=0.5, xi_alpha=0.95, xi_min=0.1, xi_max=0.9)
    assert buf.update_xi(td_ser_mean=1.0, td_hier_mean=3.0) == pytest.approx(0.739560, abs=1e-6)  # 2.8397 / 3.8397
    assert buf.xi == pytest.approx(0.739560, abs=1e-6)
    buf.add(*rows(0, 1, OBS + GOAL, ACT))
    assert buf.n_hier(256) == 189  # int(0.7396 * 256 = 189.3)
    assert buf.update_xi(2.0, 2.0) == pytest.approx(0.5)
    assert buf.update_xi(1.0, 100.0) == 0.9  # 0.987 clipped
    assert buf.update_xi(1.0, 0.0) == 0.1  # 0 clipped
    assert buf.update_xi(0.0, 0.0) == 0.5  # 0/0 guarded
    assert buf.update_xi(0.4, 0.1) == pytest.approx(0.211321, abs=1e-6)  # 0.1122 / (0.1122 + 0.4188)
    flat = hier(xi_mode="prioritized", xi_alpha=0.0)  # footnote 11: alpha_p = 0 gives 0.5
    assert flat.update_xi(1.0, 50.0) == 0.5


@pytest.mark.parametrize("alpha_p, td_ser, td_hier, xi", [
    (0.5, 1.0, 4.0, 2 / 3),  # sqrt: 2 / (2 + 1)
    (0.5, 16.0, 9.0, 3 / 7),  # 3 / (3 + 4)
    (1.0, 0.6, 0.2, 0.25),  # alpha_p = 1: the plain share of the TD means, 0.2 / 0.8
])
def test_xi_prioritized_eq4_hand_computed_points(alpha_p, td_ser, td_hier, xi):
    buf = hier(xi_mode="prioritized", xi_alpha=alpha_p, xi_min=0.0, xi_max=1.0)
    assert buf.update_xi(td_ser_mean=td_ser, td_hier_mean=td_hier) == pytest.approx(xi)


@pytest.mark.parametrize("kwargs, allowed", [
    ({"lambda_mode": "adaptive"}, LAMBDA_MODES),
    ({"xi_mode": "priority"}, XI_MODES),
    ({"lambda_profile": "cubic"}, PROFILES),
])
def test_bad_modes_name_allowed_values(kwargs, allowed):
    with pytest.raises(ValueError) as excinfo:
        hier(**kwargs)
    assert_names_allowed(excinfo, allowed)
    assert next(iter(kwargs.values())) in str(excinfo.value)


@pytest.mark.parametrize("xi", [-0.1, 1.5])
def test_xi_outside_unit_interval_raises(xi):
    with pytest.raises(ValueError):
        hier(xi=xi)


# ---------------------------------------------------------------- sample_mixed

def mixed_buffers(per=True):
    b_ser = PrioritizedReplayBuffer(200, 3, 2) if per else ReplayBuffer(200, 3, 2)
    b_ser.add(*rows(0, 100))
    if per:
        b_ser.update_priorities(np.arange(100), np.linspace(0, 3, 100))
    b_hier = hier(3, 2, xi=0.25)
    b_hier.add(*rows(-20, 10))  # negative row numbers: easy to tell apart
    return b_ser, b_hier


def test_sample_mixed_layout_with_per():
    b_ser, b_hier = mixed_buffers(per=True)
    batch, n_ser = sample_mixed(b_ser, b_hier, 256, np.random.default_rng(0), beta=0.4)
    assert n_ser == 192
    for a in batch:
        assert len(a) == 256
    assert batch.obs.shape == (256, 3) and batch.weights.dtype == np.float32
    assert batch.idx.dtype == np.int64
    np.testing.assert_array_equal(batch.obs[:n_ser], b_ser.obs[batch.idx[:n_ser]])
    np.testing.assert_array_equal(batch.obs[n_ser:], b_hier.obs[batch.idx[n_ser:]])
    assert np.all(batch.obs[:n_ser, 0] >= 0) and np.all(batch.obs[n_ser:, 0] < 0)
    np.testing.assert_array_equal(batch.next_obs, batch.obs + 0.5)
    ser_w = batch.weights[:n_ser]
    assert ser_w.max() == 1.0 and ser_w.min() < 1.0  # PER IS weights on the B_ser part
    np.testing.assert_array_equal(batch.weights[n_ser:], 1.0)  # B_hier part unscaled


def test_sample_mixed_without_hier_or_with_empty_hier():
    b_ser, _ = mixed_buffers(per=False)
    batch, n_ser = sample_mixed(b_ser, None, 64, np.random.default_rng(0), beta=0.4)
    assert n_ser == 64 and len(batch.idx) == 64
    np.testing.assert_array_equal(batch.weights, 1.0)
    batch, n_ser = sample_mixed(b_ser, hier(3, 2, xi=0.5), 64, np.random.default_rng(0), beta=0.4)
    assert n_ser == 64 and len(batch.obs) == 64


def test_sample_mixed_all_from_hier():
    b_ser, b_hier = mixed_buffers(per=True)
    b_hier.xi = 1.0
    batch, n_ser = sample_mixed(b_ser, b_hier, 32, np.random.default_rng(0), beta=0.4)
    assert n_ser == 0 and len(batch.idx) == 32 and np.all(batch.obs[:, 0] < 0)


# ---------------------------------------------------------------- update_priorities (Alg. 1 lines 28-30)

def routed_batch(n_ser, ser_idx, hier_idx):
    """A batch laid out as sample_mixed lays it out: n_ser B_ser rows (their B_ser indices), then B_hier rows."""
    idx = np.array([*ser_idx, *hier_idx], np.int64)
    n = len(idx)
    assert n_ser == len(ser_idx)
    return Batch(np.zeros((n, 3), np.float32), np.zeros((n, 2), np.float32), np.zeros(n, np.float32),
                 np.zeros((n, 3), np.float32), np.zeros(n, np.float32), np.ones(n, np.float32), idx)


def per_and_hier(alpha_p=0.5, xi_max=1.0):
    b_ser = PrioritizedReplayBuffer(16, 3, 2, alpha=0.5, eps=1e-12)
    b_ser.add(*rows(0, 10))  # every leaf at the max priority 1.0
    b_hier = hier(3, 2, xi_mode="prioritized", xi=0.25, xi_alpha=alpha_p, xi_min=0.0, xi_max=xi_max)
    b_hier.add(*rows(-20, 4))
    return b_ser, b_hier


def test_update_priorities_gives_each_part_its_own_td():
    """Six B_ser rows (indices 4..9 of B_ser), then two B_hier rows (indices 0 and 1 of B_hier). PER re-prioritises
    the six B_ser rows with their own |TD| and nothing else; Eq. 4 takes mean |TD| 1.0 for B_ser and 4.0 for B_hier:
    xi = 4^0.5 / (4^0.5 + 1^0.5) = 2/3 (swapped: 1/3)."""
    b_ser, b_hier = per_and_hier()
    batch = routed_batch(6, [4, 5, 6, 7, 8, 9], [0, 1])
    td_abs = np.array([0.25, 1.0, 2.25, 0.25, 1.0, 1.25, 3.0, 5.0])  # B_ser mean 1.0; B_hier mean 4.0
    update_priorities(b_ser, b_hier, batch, 6, td_abs)
    np.testing.assert_allclose(b_ser.tree[np.arange(4, 10)], [0.5, 1.0, 1.5, 0.5, 1.0, np.sqrt(1.25)])  # |TD|^0.5
    np.testing.assert_array_equal(b_ser.tree[np.arange(4)], 1.0)  # B_ser rows 0-3 (the B_hier rows' indices) kept
    assert b_ser.tree.total() == pytest.approx(4 + 0.5 + 1.0 + 1.5 + 0.5 + 1.0 + np.sqrt(1.25))
    assert b_hier.xi == pytest.approx(2 / 3)


def test_update_priorities_without_b_ser_rows():
    """xi = 1 draws the whole batch from B_hier: B_ser's mean |TD| counts as 0, so Eq. 4 gives 1, clipped to
    xi_max; PER has no row to re-prioritise."""
    b_ser, b_hier = per_and_hier(xi_max=0.9)
    before = b_ser.tree.tree.copy()
    update_priorities(b_ser, b_hier, routed_batch(0, [], [0, 1, 2]), 0, np.array([3.0, 5.0, 1.0]))
    assert b_hier.xi == 0.9
    np.testing.assert_array_equal(b_ser.tree.tree, before)


def test_update_priorities_without_b_hier_rows():
    """B_hier empty (or no HiER): every row is a B_ser row; xi keeps its value."""
    b_ser, b_hier = per_and_hier()
    update_priorities(b_ser, b_hier, routed_batch(3, [0, 1, 2], []), 3, np.array([4.0, 9.0, 0.0]))
    np.testing.assert_allclose(b_ser.tree[np.arange(3)], [2.0, 3.0, 1e-6])
    assert b_hier.xi == 0.25
    update_priorities(b_ser, None, routed_batch(2, [3, 4], []), 2, np.array([16.0, 0.25]))
    np.testing.assert_allclose(b_ser.tree[np.arange(3, 5)], [4.0, 0.5])


def test_update_priorities_after_sample_mixed():
    """The layout sample_mixed returns is the one update_priorities reads: a B_ser row's TD reaches its B_ser leaf."""
    b_ser, b_hier = per_and_hier()
    batch, n_ser = sample_mixed(b_ser, b_hier, 8, np.random.default_rng(0), beta=0.4)
    assert n_ser == 6
    td_abs = np.where(np.arange(8) < n_ser, batch.obs[:, 0] + 1.0, 100.0)  # B_ser row i: |TD| = i + 1
    update_priorities(b_ser, b_hier, batch, n_ser, td_abs)
    drawn = np.unique(batch.idx[:n_ser])
    np.testing.assert_allclose(b_ser.tree[drawn], np.sqrt(drawn + 1.0))
    np.testing.assert_array_equal(b_ser.tree[np.setdiff1d(np.arange(10), drawn)], 1.0)
    ser_mean = float(np.mean(batch.obs[:n_ser, 0] + 1.0))
    assert b_hier.xi == pytest.approx(10.0 / (10.0 + np.sqrt(ser_mean)))  # Eq. 4 with B_hier's mean |TD| 100


# ---------------------------------------------------------------- checkpoints

def assert_same_storage(a, b):
    assert (a.pos, a.size, a.capacity) == (b.pos, b.size, b.capacity)
    for name in ("obs", "act", "rew", "next_obs", "term"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_replay_buffer_state_dict_round_trip():
    buf = ReplayBuffer(8, 3, 2)
    buf.add(*rows(0, 5))
    state = buf.state_dict()
    buf.add(*rows(5, 1))  # the state must be a copy
    other = ReplayBuffer(8, 3, 2)
    other.add(*rows(50, 8))  # stale content must not survive the load
    other.load_state_dict(state)
    fresh = ReplayBuffer(8, 3, 2)
    fresh.add(*rows(0, 5))
    assert_same_storage(other, fresh)


@pytest.mark.parametrize("n_rows", [30, 70])  # partly filled, wrapped around
def test_per_state_dict_round_trip_restores_tree(n_rows):
    buf = PrioritizedReplayBuffer(50, 3, 2, alpha=0.6)
    buf.add(*rows(0, n_rows))
    rng = np.random.default_rng(9)
    buf.update_priorities(rng.integers(0, buf.size, 40), rng.uniform(0, 4, 40))
    state = buf.state_dict()
    other = PrioritizedReplayBuffer(50, 3, 2, alpha=0.6)
    other.load_state_dict(state)
    assert_same_storage(other, buf)
    np.testing.assert_array_equal(other.tree.tree, buf.tree.tree)
    assert other.max_priority == buf.max_priority
    a, b = buf.sample(64, np.random.default_rng(1)), other.sample(64, np.random.default_rng(1))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_highlight_state_dict_round_trip():
    kwargs = dict(lambda_mode="ama", ama_w=2, xi_mode="prioritized")
    buf = hier(**kwargs)
    ep = make_episode(T=3)
    for R in (-60.0, -45.0, -30.0):
        buf.store_episode(ep.transitions(), R, 0)
    buf.update_xi(1.0, 2.0)
    other = hier(**kwargs)
    other.load_state_dict(buf.state_dict())
    assert_same_storage(other, buf)
    assert (other.lam, other.xi) == (buf.lam, buf.xi)
    assert other.returns.state_dict() == buf.returns.state_dict()
    assert other.update_lambda(0) == buf.update_lambda(0) == pytest.approx(10 - 37.5)
    assert (other.offered, other.admitted) == (buf.offered, buf.admitted) == (3, 2)  # -60 is not above lambda_0 -50


def test_highlight_counts_offered_and_admitted_episodes():
    buf = hier(lambda_mode="fix", lambda_fix=-20.0)
    ep = make_episode(T=2)
    for R in (-30.0, -20.0, -10.0, -5.0):  # strictly greater than lambda: the last two
        buf.store_episode(ep.transitions(), R, 0)
    assert (buf.offered, buf.admitted, len(buf)) == (4, 2, 4)


def plain_leaves(x):
    """The leaves of nested dicts / lists / tuples that are neither numpy arrays nor plain python data."""
    if isinstance(x, dict):
        return [leaf for v in x.values() for leaf in plain_leaves(v)]
    if isinstance(x, (list, tuple)):
        return [leaf for v in x for leaf in plain_leaves(v)]
    plain = isinstance(x, (np.ndarray, str, int, float, bool, type(None))) and not isinstance(x, np.generic)
    return [] if plain else [x]  # np.float64 is a float: numpy scalars are not plain


def test_state_dicts_hold_arrays_and_plain_data_only():
    """The scripts turn the arrays into tensors for torch.load(weights_only=True): a numpy scalar would be refused."""
    per = PrioritizedReplayBuffer(10, 3, 2)
    per.add(*rows(0, 4))
    per.update_priorities(np.arange(4), np.float32([0.5, 1, 2, 3]))
    buf = hier(lambda_mode="ama", ama_w=2, xi_mode="prioritized")
    ep = make_episode(T=3)
    for R in (np.float32(-40.0), -30.0, -20.0):  # whatever the caller passes
        buf.store_episode(ep.transitions(), R, 0)
    buf.update_xi(np.float32(1.0), np.float64(2.0))
    for part in (per, buf, ep):
        assert plain_leaves(part.state_dict()) == []
