"""Tests of curriculum.py: the c schedules (Eqs. 5-7), the paper mazes, goal-env functions, E2HISEWrapper."""
import os
import signal
import sys

import gymnasium as gym
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from conftest import AGENTS, load_agent  # noqa: E402

import curriculum  # noqa: E402
from curriculum import E2HISEWrapper, ISECurriculum, SuccessEndsEpisode, env_family, goal_env_functions  # noqa: E402

curriculum.register_paper_mazes()
_ENVS = {}


def make(env_id, tag="raw", **kwargs):
    """One env per (id, tag), reused across tests (PyBullet envs are slow to create)."""
    key = (env_id, tag, tuple(sorted(kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, **kwargs)
    return _ENVS[key]


@pytest.fixture(autouse=True)
def no_hang():
    """Fail (instead of hanging) a test that runs longer than 60 s."""

    def fail(signum, frame):
        raise TimeoutError("test ran past 60 s (a reset hangs?)")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def feed(cur, successes, step=0):
    """c after each update for a sequence of training successes."""
    return [cur.update(bool(s), step) for s in successes]


# ------------------------------------------------------------------------------------------------
# c schedules
# ------------------------------------------------------------------------------------------------
def test_none_keeps_c_at_one():
    cur = ISECurriculum("none", 1000)
    assert cur.c == 1.0
    assert feed(cur, [0, 1, 0]) == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("kind,t,expected", [
    ("linear", 0, 0.0), ("linear", 400, 0.5), ("linear", 800, 1.0), ("linear", 1000, 1.0),
    ("sqrt", 200, 0.5), ("sqrt", 800, 1.0), ("quad", 400, 0.25), ("quad", 900, 1.0),
])
def test_predefined_profile_with_saturation(kind, t, expected):
    cur = ISECurriculum("predefined", 1000, z_sat=0.8, profile=kind)
    assert cur.c == 0.0  # Alg. 1 line 1
    assert cur.update(True, t) == pytest.approx(expected)
    assert cur.c <= 1.0


def test_self_paced_window_emptied_and_restarted():
    cur = ISECurriculum("self-paced", 1000, w=4)  # delta 0.05, psi_high 0.8, psi_low 0.2
    assert cur.delta == 0.05
    c = feed(cur, [1, 1, 1, 1])  # no update before the window is full
    assert c[:3] == [0.0, 0.0, 0.0] and c[3] == pytest.approx(0.05)
    assert len(cur.window) == 0  # emptied after the update
    c = feed(cur, [1, 1, 1, 1])  # restarts only after w new episodes
    assert c[:3] == pytest.approx([0.05] * 3) and c[3] == pytest.approx(0.10)
    # between the thresholds: no change, the window keeps sliding
    c = feed(cur, [1, 1, 0, 0, 1, 1, 1])  # means: -, -, -, .5, .5, .5, .75
    assert c == pytest.approx([0.10] * 7) and len(cur.window) == 4
    assert cur.update(True, 0) == pytest.approx(0.15)  # window [1, 1, 1, 1]: mean 1 > 0.8
    assert feed(cur, [0, 0, 0, 0]) == pytest.approx([0.15, 0.15, 0.15, 0.10])  # mean 0 < 0.2
    # exactly on a threshold: no update (strict inequalities of Eq. 5)
    cur = ISECurriculum("self-paced", 1000, w=5)
    assert feed(cur, [1, 1, 1, 1, 0]) == [0.0] * 5  # mean 0.8 is not > 0.8
    assert feed(cur, [0, 0, 0]) == [0.0] * 3  # last five: [1, 0, 0, 0, 0], mean 0.2 is not < 0.2
    assert len(cur.window) == 5


def test_self_paced_clipping():
    cur = ISECurriculum("self-paced", 1000, w=2, delta=0.6)
    assert feed(cur, [0, 0]) == [0.0, 0.0]  # max(0, 0 - 0.6)
    assert len(cur.window) == 0  # an update at the bound still empties the window
    assert feed(cur, [1, 1, 1, 1]) == pytest.approx([0.0, 0.6, 0.6, 1.0])
    assert cur.c == 1.0  # min(1, 1.2), exactly 1
    assert feed(cur, [1, 1]) == [1.0, 1.0]


def test_control_updates_every_episode_after_w():
    cur = ISECurriculum("control", 1000, w=4, psi=0.5)  # delta 0.01
    assert cur.delta == 0.01
    c = feed(cur, [1, 1, 1, 1])  # j <= w: no update
    assert c == [0.0] * 4
    c = feed(cur, [0, 0, 0, 1])  # last four: [1,1,1,0] .75, [1,1,0,0] .5 (>= psi), [1,0,0,0] .25, [0,0,0,1] .25
    assert c == pytest.approx([0.01, 0.02, 0.01, 0.0])
    assert len(cur.window) == 4  # sliding, never emptied
    assert cur.update(False, 0) == 0.0  # clipped at 0
    cur = ISECurriculum("control", 1000, w=1, psi=0.8, delta=0.4)
    assert feed(cur, [1, 1, 1, 1, 0]) == pytest.approx([0.0, 0.4, 0.8, 1.0, 0.6])  # clipped at 1


def test_control_adaptive_psi_from_eval_history():
    cur = ISECurriculum("control-adaptive", 1000, w=2, psi_shift=0.2, psi_max=0.9, eval_w=3)
    assert cur.psi_j == pytest.approx(0.2)  # no evaluation yet: Delta + 0
    assert feed(cur, [0, 0, 1]) == pytest.approx([0.0, 0.0, 0.01])  # j = 3 > 2: mean .5 >= .2
    for rate, psi_j in [(0.5, 0.7), (0.9, 0.9), (1.0, 0.9), (0.0, 0.2 + 1.9 / 3)]:  # psi_max caps at 0.9
        cur.record_eval(rate)
        assert cur.psi_j == pytest.approx(psi_j)
    # now psi_j = 0.8333: window [1, 1] -> +delta, window [1, 0] -> -delta
    assert feed(cur, [1, 0]) == pytest.approx([0.02, 0.01])
    # fixed-target control ignores the evaluations
    ctrl = ISECurriculum("control", 1000, psi=0.8)
    ctrl.record_eval(0.0)
    assert ctrl.psi_j == 0.8


@pytest.mark.parametrize("kwargs,flag", [
    ({"mode": "easy"}, "--ise"),
    ({"total_timesteps": 0}, "--total-timesteps"),
    ({"z_sat": 0.0}, "--ise-z-sat"), ({"z_sat": 1.5}, "--ise-z-sat"),
    ({"profile": "cubic"}, "--ise-profile"),
    ({"psi_low": -0.1}, "--ise-psi-low"), ({"psi_high": 1.1}, "--ise-psi-high"),
    ({"psi_low": 0.9, "psi_high": 0.5}, "--ise-psi-low"),
    ({"delta": 0.0}, "--ise-delta"), ({"delta": 2.0}, "--ise-delta"),
    ({"w": 0}, "--ise-w"), ({"w": 2.5}, "--ise-w"), ({"eval_w": 0}, "--ise-eval-w"),
    ({"psi": 1.2}, "--ise-psi"), ({"psi_shift": -1.0}, "--ise-psi-shift"), ({"psi_max": 2.0}, "--ise-psi-max"),
])
def test_bad_parameters_name_the_flag(kwargs, flag):
    args = {"mode": "self-paced", "total_timesteps": 1000, **kwargs}
    with pytest.raises(ValueError, match=f"{flag} "):
        ISECurriculum(args.pop("mode"), args.pop("total_timesteps"), **args)


def test_record_eval_rejects_bad_rate():
    with pytest.raises(ValueError):
        ISECurriculum("control-adaptive", 10).record_eval(float("nan"))


@pytest.mark.parametrize("mode", ["self-paced", "control", "control-adaptive", "predefined"])
def test_state_dict_round_trip(mode):
    rng = np.random.default_rng(0)
    a = ISECurriculum(mode, 500, w=5)
    for t in range(37):
        a.update(bool(rng.random() < 0.9), t)
    a.record_eval(0.6)
    b = ISECurriculum(mode, 500, w=5)
    b.load_state_dict(a.state_dict())
    assert b.c == a.c and b.psi_j == a.psi_j
    successes = rng.random(40) < 0.7
    assert feed(a, successes, 100) == feed(b, successes, 100)
    with pytest.raises(ValueError, match="--ise"):
        ISECurriculum("none", 500).load_state_dict(a.state_dict())


# ------------------------------------------------------------------------------------------------
# Paper mazes
# ------------------------------------------------------------------------------------------------
def test_paper_mazes_registered():
    curriculum.register_paper_mazes()  # idempotent
    for env_id in ("PointMaze-Wall-v3", "PointMaze-S-v3"):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 500
        env = make(env_id)
        u = env.unwrapped
        assert not u.continuing_task and u.reward_type == "sparse"
        assert u.maze.maze_map == curriculum.PAPER_MAZES[env_id]
        assert env_family(env) == "maze"


def test_paper_maze_reward_and_termination():
    env = make("PointMaze-Wall-v3")
    u = env.unwrapped
    env.action_space.seed(0)
    o, _ = env.reset(seed=0)
    for t in range(1, 501):  # random actions from the r cells never reach the g cells in 500 steps
        o, r, terminated, truncated, info = env.step(env.action_space.sample())
        assert r == -1.0 and not info["success"] and not terminated
        assert u.compute_reward(o["achieved_goal"], o["desired_goal"], info) == r  # HER sees the same reward
        assert truncated == (t == 500)
    o, _ = env.reset(seed=1)
    u.goal = o["achieved_goal"].copy()  # put the goal under the point: the next step succeeds
    o, r, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert r == 0.0 and terminated and info["success"]
    assert u.compute_reward(o["achieved_goal"], o["desired_goal"], info) == 0.0
    ag, dg = np.zeros((3, 2)), np.array([[0, 0], [0, 0.45], [0, 0.46]])  # success iff distance <= 0.45
    compute_reward, compute_terminated, _ = goal_env_functions(env)
    np.testing.assert_array_equal(compute_reward(ag, dg), [0, 0, -1])
    np.testing.assert_array_equal(compute_terminated(ag, dg), [u.compute_terminated(a, d, {}) for a, d in zip(ag, dg)])
    np.testing.assert_array_equal(compute_terminated(ag, dg), [1, 1, 0])


# ------------------------------------------------------------------------------------------------
# Goal-env functions
# ------------------------------------------------------------------------------------------------
def own_terminated(env, a, d, success_ends):
    """The termination decision for one (achieved, desired) pair: the env's own, or success where it ends episodes."""
    u = env.unwrapped
    if env_family(env) == "panda":
        return bool(u.task.is_success(a, d))
    if success_ends and env_family(env) == "fetch":
        return bool(u._is_success(a, d))
    return bool(u.compute_terminated(a, d, {}))


@pytest.mark.parametrize("success_ends", [True, False])
@pytest.mark.parametrize("env_id,key", [("PandaPush-v3", "is_success"), ("FetchPush-v4", "is_success"),
                                        ("PointMaze-S-v3", "success")])
def test_goal_env_functions_match_env(env_id, key, success_ends):
    """Relabelled reward and terminated equal the env's step (with SuccessEndsEpisode when success ends episodes)."""
    env = SuccessEndsEpisode(make(env_id)) if success_ends else make(env_id)
    u = env.unwrapped
    compute_reward, compute_terminated, success_key = goal_env_functions(env, success_ends)
    assert success_key == key
    env.action_space.seed(0)
    o, _ = env.reset(seed=0)
    ag, dg, rew, term = [], [], [], []
    for t in range(150):
        if t % 6 == 5:  # move the goal onto the achieved goal so that real steps succeed too
            if env_family(env) == "panda":
                u.task.goal = o["achieved_goal"].astype(np.float64)
            else:
                u.goal = o["achieved_goal"].astype(np.float64)
        o2, r, terminated, truncated, info = env.step(env.action_space.sample())
        assert bool(info[success_key]) == (r == 0.0)
        ag.append(o2["achieved_goal"]), dg.append(o2["desired_goal"]), rew.append(r), term.append(terminated)
        o = env.reset()[0] if terminated or truncated else o2
    ag, dg = np.array(ag), np.array(dg)
    assert np.max(rew) == 0.0 and np.min(rew) == -1.0
    assert any(term) == (env_family(env) != "fetch" or success_ends)  # Fetch alone never terminates
    out_r, out_t = compute_reward(ag, dg), compute_terminated(ag, dg)
    assert out_r.dtype == np.float32 and out_r.shape == (len(ag),) and out_t.shape == (len(ag),)
    np.testing.assert_array_equal(out_r, np.array(rew, dtype=np.float32))
    np.testing.assert_array_equal(out_t, np.array(term, dtype=np.float32))
    # relabelled goals (as HER makes them), including pairs right at the success radius
    rng = np.random.default_rng(0)
    radius = curriculum.MAZE_GOAL_RADIUS if env_family(env) == "maze" else 0.05
    direction = rng.normal(size=ag.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    near = ag + direction * radius * rng.choice([0.999, 1.001], size=(len(ag), 1))
    for goals in (ag[rng.permutation(len(ag))], near):
        goals = goals.astype(ag.dtype)
        expected_r = [float(u.compute_reward(a, d, {})) for a, d in zip(ag, goals)]
        expected_t = [own_terminated(env, a, d, success_ends) for a, d in zip(ag, goals)]
        np.testing.assert_array_equal(compute_reward(ag, goals), np.array(expected_r, dtype=np.float32))
        np.testing.assert_array_equal(compute_terminated(ag, goals), np.array(expected_t, dtype=np.float32))
        assert 0 < sum(expected_r) + len(ag) < len(ag)  # both outcomes occur


def test_success_ends_episode_wrapper_on_fetch():
    """Fetch never terminates by itself; SuccessEndsEpisode ends the episode at the first successful step."""
    env = SuccessEndsEpisode(make("FetchPush-v4"))
    o, _ = env.reset(seed=0)
    zero = np.zeros(env.action_space.shape)
    _, r, terminated, truncated, info = env.step(zero)
    assert (r, terminated, truncated, info["is_success"]) == (-1.0, False, False, 0.0)
    env.unwrapped.goal = o["achieved_goal"].astype(np.float64)  # the object is now on the goal
    _, r, terminated, truncated, info = env.step(zero)
    assert (r, terminated, truncated, info["is_success"]) == (0.0, True, False, 1.0)


def test_continuing_maze_never_terminates():
    env = make("PointMaze_UMaze-v3")
    compute_reward, compute_terminated, key = goal_env_functions(env, success_ends_episode=False)
    ag = np.zeros((2, 2))
    np.testing.assert_array_equal(compute_terminated(ag, ag), [0.0, 0.0])
    _, ends_on_success, _ = goal_env_functions(env, success_ends_episode=True)
    np.testing.assert_array_equal(ends_on_success(ag, ag + [[0.0, 0.4], [0.0, 0.5]]), [1.0, 0.0])
    np.testing.assert_array_equal(compute_reward(ag, ag), [1.0, 1.0])  # the env's own (unshifted) reward
    assert key == "success"


class TinyGoalEnv(gym.Env):
    """A goal env of no supported family: 1-D goals, success within 0.1, not vectorised termination."""

    observation_space = gym.spaces.Dict({k: gym.spaces.Box(-1, 1, (1,)) for k in
                                         ("observation", "achieved_goal", "desired_goal")})
    action_space = gym.spaces.Box(-1, 1, (1,))

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -(np.abs(achieved_goal - desired_goal)[..., 0] > 0.1).astype(np.float32)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return bool(abs(float(achieved_goal[0] - desired_goal[0])) <= 0.1)


def test_goal_env_functions_fallback_and_errors():
    env = gym.wrappers.TimeLimit(TinyGoalEnv(), 10)
    assert env_family(env) is None
    compute_reward, compute_terminated, key = goal_env_functions(env)
    ag, dg = np.array([[0.0], [0.0]]), np.array([[0.05], [0.5]])
    np.testing.assert_array_equal(compute_reward(ag, dg), [0.0, -1.0])
    np.testing.assert_array_equal(compute_terminated(ag, dg), [1.0, 0.0])
    assert key == "is_success"
    with pytest.raises(ValueError, match="--env-id"):
        goal_env_functions(gym.make("CartPole-v1"))


# ------------------------------------------------------------------------------------------------
# E2HISEWrapper
# ------------------------------------------------------------------------------------------------
def assert_same_obs(a, b):
    for k in ("observation", "achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize("env_id", ["PandaSlide-v3", "PandaPickAndPlace-v3", "FetchPush-v4", "FetchSlide-v4",
                                    "PointMaze-S-v3"])
def test_c_one_is_the_envs_own_distribution(env_id):
    raw, wrapped = make(env_id), E2HISEWrapper(make(env_id, "wrapped"))
    wrapped.set_c(0.3)  # use a shrunk mu_0 first: c = 1 afterwards must restore everything exactly
    wrapped.reset(seed=123)
    wrapped.step(wrapped.action_space.sample())
    wrapped.set_c(1.0)
    assert wrapped.c == 1.0
    # panda-gym reseeds its task from OS entropy on reset(seed=None), and PyBullet keeps some state across
    # resets (equal reset observations, steps that depend on the history): compare seeded resets only there
    mujoco = env_family(raw) != "panda"
    for seed in (0, 1, 7):
        assert_same_obs(raw.reset(seed=seed)[0], wrapped.reset(seed=seed)[0])
        if mujoco:
            for action in np.random.default_rng(seed).uniform(-1, 1, (3, *raw.action_space.shape)):
                assert_same_obs(raw.step(action)[0], wrapped.step(action)[0])
            assert_same_obs(raw.reset()[0], wrapped.reset()[0])


def test_attributes_restored_after_a_shrunk_reset():
    env = E2HISEWrapper(make("PandaPickAndPlace-v3", "wrapped"), c=0.5)
    task = env.unwrapped.task
    saved = [getattr(task, n) for pair in curriculum.PANDA_RANGES for n in pair]
    env.reset(seed=0)
    assert all(getattr(task, n) is s for n, s in zip([n for p in curriculum.PANDA_RANGES for n in p], saved))
    env = E2HISEWrapper(make("FetchPush-v4", "wrapped"), c=0.5)
    u, obj_range = env.unwrapped, env.unwrapped.obj_range
    env.reset(seed=0)
    assert u.obj_range is obj_range and "_reset_sim" not in u.__dict__ and u.has_object
    env = E2HISEWrapper(make("PointMaze-S-v3", "wrapped"), c=0.5)
    u = env.unwrapped
    env.reset(seed=0)
    assert u.position_noise_range == 0.25 and "generate_target_goal" not in u.__dict__
    assert "generate_reset_pos" not in u.__dict__


@pytest.mark.parametrize("env_id", ["PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3"])
def test_c_zero_panda_centre(env_id):
    """c = 0: one state-goal pair at the authors' centres, the object and the goal on the table, so on Push and
    PickAndPlace the goal lies on the object (the curriculum starts easy); the robot start is unchanged."""
    env = E2HISEWrapper(make(env_id, "wrapped"), c=0.0)
    task = env.unwrapped.task
    z0 = task.object_size / 2
    mid = lambda low, high: np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, z0])  # noqa: E731
    obj, goal = mid(task.obj_range_low, task.obj_range_high), mid(task.goal_range_low, task.goal_range_high)
    ee = make(env_id).reset(seed=0)[0]["observation"][:3]
    for seed in range(5):
        o, _ = env.reset(seed=seed)
        np.testing.assert_allclose(o["achieved_goal"], obj, atol=1e-6)
        np.testing.assert_allclose(o["desired_goal"], goal, atol=1e-6)
        np.testing.assert_array_equal(o["observation"][:3], ee)  # robot start unchanged
    if "Slide" in env_id:
        np.testing.assert_allclose(goal, [0.4, 0.0, z0])
    else:
        np.testing.assert_allclose(goal, obj)  # the goal on the object


def test_pick_and_place_goal_height_grows_with_c():
    """PickAndPlace: the goal's height above the table is U(0, 0.2 c), 30 % of goals on the table at every c."""
    env = E2HISEWrapper(make("PandaPickAndPlace-v3", "wrapped"))
    z0 = env.unwrapped.task.object_size / 2
    for c in (0.25, 0.5):
        env.set_c(c)
        heights = np.array([env.reset(seed=s)[0]["desired_goal"][2] - z0 for s in range(200)])
        assert heights.min() >= -1e-6 and heights.max() <= 0.2 * c + 1e-6
        assert heights.max() > 0.15 * c  # the whole range is used
        assert 0.15 < np.mean(heights < 1e-6) < 0.45  # panda-gym's 30 % table goals


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "FetchSlide-v4", "FetchReach-v4"])
def test_c_zero_fetch_centre(env_id):
    env = E2HISEWrapper(make(env_id, "wrapped"), c=0.0)
    u = env.unwrapped
    grip = u.initial_gripper_xpos
    for seed in (0, 1, 2, None, None):
        o, _ = env.reset(seed=seed)
        if u.has_object:
            np.testing.assert_allclose(o["achieved_goal"][:2], grip[:2], atol=1e-9)  # offset 0 from the gripper
            goal = grip + u.target_offset  # the env's goal rule with zero noise, on the table
            goal[2] = u.height_offset
            np.testing.assert_allclose(o["desired_goal"], goal, atol=1e-9)
        else:
            np.testing.assert_allclose(o["desired_goal"], grip, atol=1e-9)


@pytest.mark.parametrize("env_id,reset_cell,goal_cell", [("PointMaze-S-v3", (3, 1), (3, 5)),
                                                         ("PointMaze-Wall-v3", (3, 1), (3, 4)),
                                                         ("PointMaze_UMaze-v3", (1, 2), (2, 3))])
def test_c_zero_maze_nearest_cells(env_id, reset_cell, goal_cell):
    env = E2HISEWrapper(make(env_id, "wrapped"), c=0.0)  # UMaze: reset and goal cell sets coincide
    maze = env.unwrapped.maze
    for seed in (0, 1, None, None):
        o, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(o["achieved_goal"], maze.cell_rowcol_to_xy(np.array(reset_cell)))
        np.testing.assert_array_equal(o["desired_goal"], maze.cell_rowcol_to_xy(np.array(goal_cell)))


def test_c_half_within_scaled_ranges():
    n = 30
    # panda Push: object and goal xy ~ U(-0.075, 0.075)^2 (the env's +-0.15 halved)
    env = E2HISEWrapper(make("PandaPush-v3", "wrapped"), c=0.5)
    xy = np.array([np.concatenate([o["achieved_goal"][:2], o["desired_goal"][:2]])
                   for o in (env.reset(seed=s)[0] for s in range(n))])
    assert np.abs(xy).max() <= 0.075 + 1e-6 and np.abs(xy).max() > 0.06
    # Fetch Push: offsets in the halved square, object at least 0.05 (halved 0.1) from the gripper
    env = E2HISEWrapper(make("FetchPush-v4", "wrapped"), c=0.5)
    u = env.unwrapped
    for s in range(n):
        o, _ = env.reset(seed=s)
        obj = o["achieved_goal"][:2] - u.initial_gripper_xpos[:2]
        goal = o["desired_goal"][:2] - u.initial_gripper_xpos[:2]
        assert np.abs(obj).max() <= 0.075 + 1e-9 and np.linalg.norm(obj) >= 0.05 - 1e-9
        assert np.abs(goal).max() <= 0.075 + 1e-9
    # maze S: the ceil(0.5 * 5) = 3 middle cells of each column, jitter within +-0.125
    env = E2HISEWrapper(make("PointMaze-S-v3", "wrapped"), c=0.5)
    maze = env.unwrapped.maze
    resets = [maze.cell_rowcol_to_xy(np.array([i, 1])) for i in (2, 3, 4)]
    goals = [maze.cell_rowcol_to_xy(np.array([i, 5])) for i in (2, 3, 4)]
    used = set()
    for s in range(n):
        o, _ = env.reset(seed=s)
        for pos, cells, name in ((o["achieved_goal"], resets, "r"), (o["desired_goal"], goals, "g")):
            dist = [np.abs(pos - cell).max() for cell in cells]
            assert min(dist) <= 0.125 + 1e-9
            used.add((name, int(np.argmin(dist))))
    assert len(used) == 6  # all three cells of each set are used


def test_wrapper_rejects_unsupported_env_and_bad_c():
    with pytest.raises(ValueError, match="--ise"):
        E2HISEWrapper(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="--ise"):
        E2HISEWrapper(gym.wrappers.TimeLimit(TinyGoalEnv(), 10))
    env = E2HISEWrapper(make("PointMaze-S-v3", "wrapped"))
    assert env.c == 1.0
    with pytest.raises(ValueError, match="--ise"):
        env.set_c(1.5)


def test_env_family():
    assert env_family(make("PandaPush-v3")) == "panda"
    assert env_family(make("FetchPush-v4")) == "fetch"
    assert env_family(make("PointMaze-S-v3")) == "maze"
    assert env_family(gym.make("CartPole-v1")) is None


def test_off_table_on_fetch_only():
    """HER's final_valid test: a Fetch object below z = 0.35 is off the table (its top at z 0.42: where every
    FetchSlide and FetchPush reset puts it); no other family has the test."""
    env = make("FetchSlide-v4")
    obs, _ = env.reset(seed=0)
    off = curriculum.off_table(env)
    assert obs["achieved_goal"][2] > 0.4 and not off(obs["achieved_goal"][None])[0]
    np.testing.assert_array_equal(off(np.array([[1.0, 0.7, 0.36], [1.0, 0.7, 0.349], [1.5, 0.7, 0.0]])),
                                  [False, True, True])
    assert curriculum.off_table(make("PandaSlide-v3")) is None and curriculum.off_table(make("PointMaze-S-v3")) is None


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("env_id, lambda_start, H", [("PandaPush-v3", -50.0, 50), ("FetchPush-v4", -100.0, 50),
                                                     ("PointMaze-Wall-v3", -100.0, 500)])
def test_predefined_lambda_default_per_family(agent, env_id, lambda_start, H):
    """Eq. 2's default ends are the authors' per family (-50 on Panda, -100 on Fetch and the mazes, to -10), not
    -H to -H/5 (-500 to -100 on the mazes, -50 to -10 on Fetch); a flag still sets its own value."""
    module = load_agent(agent)
    env, eval_env, _, horizon, args = module.open_envs(module.Args(env_id=env_id))
    env.close()
    eval_env.close()
    assert horizon == H
    assert (args.hier_lambda_start, args.hier_lambda_end) == (lambda_start, -10.0)
    env, eval_env, _, _, args = module.open_envs(module.Args(env_id=env_id, hier_lambda_start=-30.0))
    env.close()
    eval_env.close()
    assert (args.hier_lambda_start, args.hier_lambda_end) == (-30.0, -10.0)
