"""Smoke tests: the real scripts on the real envs of each family, with tiny budgets, as subprocesses. A flag's test
shows an effect of the flag (a logged scalar, a buffer count, an optimizer's steps), not only that the run ended."""
import json
import math
import os
import re

import numpy as np
import pytest
import torch
from conftest import TINY, read_eval, run_script, tb_events

pytestmark = pytest.mark.slow  # real scripts on real envs, seconds to minutes each

FAMILIES = ["PandaSlide-v3", "FetchSlide-v4", "PointMaze-S-v3"]
ISE_MODES = ["predefined", "self-paced", "control", "control-adaptive"]
TB_TAGS = ["eval/success_rate", "eval/mean_return", "charts/episodic_return", "charts/success_rate", "charts/SPS",
           "losses/qf_loss", "losses/actor_loss", "hier/lambda", "hier/xi", "hier/buffer_size", "ise/c", "per/beta"]


def tb_tags(run_dir):
    return set(tb_events(run_dir))


@pytest.mark.parametrize("env_id", FAMILIES)
def test_headline_short_budget(agent, env_id, tmp_path):
    """The issue's short-budget headline command: HiER+ [HER] writes three eval rows, args.json, TB, summary."""
    args = ["--env-id", env_id, "--hier", "--ise", "self-paced", "--total-timesteps", "3000",
            "--random-steps", "500", "--eval-freq", "1000", "--eval-episodes", "5"]
    proc, run_dir = run_script(agent, args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = read_eval(run_dir)
    assert rows[0] == ["global_step", "success_rate", "mean_return", "mean_length"]
    assert [int(r[0]) for r in rows[1:]] == [1000, 2000, 3000]
    for r in rows[1:]:
        assert 0.0 <= float(r[1]) <= 1.0 and float(r[2]) <= 0.0
        assert 1 <= float(r[3]) <= (500 if "Maze" in env_id else 50)
    saved = json.load(open(os.path.join(run_dir, "args.json")))
    assert saved["env_id"] == env_id and saved["hier"] and saved["her"] and saved["ise"] == "self-paced"
    horizon = 500 if "Maze" in env_id else 50
    assert saved["horizon"] == horizon  # resolved defaults are recorded: Eq. 2 from -50 (Panda) or -100 (else)
    assert (saved["hier_lambda_start"], saved["hier_lambda_end"]) == (-50.0 if "Panda" in env_id else -100.0, -10.0)
    assert saved["gamma"] == (1.0 if "Maze" in env_id else 0.95)
    assert saved["hier_xi_mode"] == "fix" and saved["ise_delta"] == 0.05
    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    assert summary["global_step"] == 3000 and summary["sps"] > 0
    assert "SPS=" in proc.stdout and "eval/success_rate=" in proc.stdout
    missing = {t for t in TB_TAGS if t != "per/beta"} - tb_tags(run_dir)
    assert not missing, missing


@pytest.mark.parametrize("env_id", ["PandaPush-v3", "FetchPush-v4", "PointMaze-Wall-v3"])
@pytest.mark.parametrize("ise", ISE_MODES)
def test_every_ise_mode_with_her_per_hier(agent, env_id, ise, tmp_path):
    """HER + PER + HiER (prioritized xi) + each E2H-ISE mode runs on one task of each family."""
    steps = ["--total-timesteps", "1100", "--eval-freq", "550", "--learning-starts", "100"] if "Maze" in env_id else []
    proc, run_dir = run_script(agent, TINY + steps + ["--env-id", env_id, "--per", "--hier", "--ise", ise], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(read_eval(run_dir)) == 3
    saved = json.load(open(os.path.join(run_dir, "args.json")))
    assert saved["hier_xi_mode"] == "prioritized"  # paper: prioritized xi when PER is on
    assert set(TB_TAGS) <= tb_tags(run_dir)


def checkpoint(run_dir):
    return torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)


def stored_steps(ckpt):
    """The real transitions in B_ser at a checkpoint: every step of the episodes that had ended."""
    return ckpt["global_step"] - ckpt["parts"]["episode"]["n"]


def episodes(run_dir, until=None):
    """(end step, length, return) of each training episode that ended by step ``until``, from TensorBoard."""
    tb = tb_events(run_dir)
    returns = dict(tb["charts/episodic_return"])
    return [(step, int(n), returns[step]) for step, n in tb["charts/episodic_length"] if until is None or step <= until]


def logged(run_dir, tag):
    return [value for _, value in tb_events(run_dir)[tag]]


def no_virtual_rows(run_dir, ckpt):  # --no-her: B_ser holds the real transitions alone
    lengths = [n for _, n, _ in episodes(run_dir, ckpt["global_step"])]
    assert ckpt["parts"]["b_ser"]["size"] == stored_steps(ckpt) == sum(lengths)


def two_per_truncated_step(run_dir, ckpt):  # --her-min-move 0: k = 2 virtual rows per step of every truncated episode
    truncated = sum(n for _, n, _ in episodes(run_dir, ckpt["global_step"]) if n == 50)
    assert ckpt["parts"]["b_ser"]["size"] == stored_steps(ckpt) + 2 * truncated


def four_per_step(run_dir, ckpt):  # no HER filter: k = 4 virtual rows per real one
    assert ckpt["parts"]["b_ser"]["size"] == 5 * stored_steps(ckpt)


def lambda_fix(run_dir, ckpt):
    assert set(logged(run_dir, "hier/lambda")) == {-45.0}


def lambda_ama_w2(run_dir, ckpt):  # Eq. 3 with w = 2: lambda_0 (-50), then M + the mean of two consecutive returns
    R = [r for _, _, r in episodes(run_dir)]
    ama = {min(-10.0, 10.0 + (a + b) / 2) for a, b in zip(R, R[1:])}
    lams = set(logged(run_dir, "hier/lambda"))
    assert lams <= ama | {-50.0} and lams & ama, (lams, ama)


def lambda_sqrt_xi_prioritized(run_dir, ckpt):  # Eq. 2, sqrt profile from -1000, at the last store_episode's step
    ends = [step for step, _, _ in episodes(run_dir)] + [150, 300]  # the training and the evaluation episodes
    for step, lam in tb_events(run_dir)["hier/lambda"]:
        last = max(e for e in ends if e <= step)
        assert lam == pytest.approx(-1000 + 990 * math.sqrt(min(1.0, last / 240)), rel=1e-6), step
    xi = logged(run_dir, "hier/xi")
    assert all(0.1 <= x <= 0.9 for x in xi) and 0.5 not in xi  # Eq. 4 has moved it from Z_xi = 0.5 at every log


def xi_fix_with_per(run_dir, ckpt):  # PER would make xi prioritized; --hier-xi-mode fix keeps 0.25 while B_hier fills
    assert set(logged(run_dir, "hier/xi")) == {0.25} and ckpt["parts"]["b_hier"]["xi"] == 0.25
    assert logged(run_dir, "hier/buffer_size")[-1] > 0


def beta_z_sat_1_no_eval_in_b_hier(run_dir, ckpt):  # beta: 0.4 -> 1 over the whole budget; eval episodes not offered
    assert [(s, round(b, 6)) for s, b in tb_events(run_dir)["per/beta"]] == [(100, 0.6), (200, 0.8), (300, 1.0)]
    assert ckpt["parts"]["b_hier"]["offered"] == len(episodes(run_dir, ckpt["global_step"]))


@pytest.mark.parametrize("flags, effect", [
    (["--no-her"], no_virtual_rows),
    (["--her-k", "2", "--her-min-move", "0"], two_per_truncated_step),
    (["--hier", "--hier-lambda-mode", "fix", "--hier-lambda-fix", "-45"], lambda_fix),
    (["--hier", "--hier-lambda-mode", "ama", "--hier-ama-w", "2"], lambda_ama_w2),
    (["--hier", "--hier-lambda-profile", "sqrt", "--hier-lambda-start=-1000", "--hier-xi-mode", "prioritized"],
     lambda_sqrt_xi_prioritized),
    (["--hier", "--no-her", "--per", "--hier-xi-mode", "fix", "--hier-xi", "0.25", "--hier-lambda-mode", "fix",
      "--hier-lambda-fix=-1000"], xi_fix_with_per),
    (["--no-her-only-truncated", "--her-min-move", "0"], four_per_step),  # the authors' HER filters off
    (["--hier", "--no-hier-include-eval", "--per", "--per-beta-z-sat", "1.0"], beta_z_sat_1_no_eval_in_b_hier),
], ids=lambda x: " ".join(x) if isinstance(x, list) else "")
def test_component_flags(agent, flags, effect, tmp_path):
    """Each flag changes what runs: a buffer count of the last checkpoint, or a logged schedule."""
    proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaPush-v3", "--checkpoint-freq", "100", *flags], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(read_eval(run_dir)) == 3
    effect(run_dir, checkpoint(run_dir))


def her_goal_steps(run_dir, k):
    """(t, s, T) for each virtual row of B_ser (every episode relabelled: its T real rows, then k virtual rows per
    step t): s is the step whose next achieved goal became the row's goal. PandaReach: the achieved goal is the end
    effector's position, the first 3 entries of the observation."""
    ckpt = checkpoint(run_dir)
    b_ser, pos, found = ckpt["parts"]["b_ser"], 0, []
    obs, next_obs = b_ser["obs"].numpy(), b_ser["next_obs"].numpy()
    obs_dim = obs.shape[1] - 3  # the observation; the goal is 3-D
    for _, T, _ in episodes(run_dir, ckpt["global_step"]):
        achieved = next_obs[pos : pos + T, :3]
        virtual = obs[pos + T : pos + T + k * T]
        assert (virtual[:, :obs_dim] == np.repeat(obs[pos : pos + T, :obs_dim], k, 0)).all()  # step t, k times
        for row, goal in enumerate(virtual[:, obs_dim:]):
            [s] = np.flatnonzero((achieved == goal).all(1))
            found.append((row // k, s, T))
        pos += (1 + k) * T
    assert pos == b_ser["size"] and found
    return found


@pytest.mark.parametrize("strategy", ["final", "future", "episode"])
def test_her_strategy_picks_the_goals(agent, strategy, tmp_path):
    """--her-strategy reaches B_ser: final relabels with the last step's achieved goal, future with one of step t or
    later (not always the last), episode with one of any step (earlier ones too)."""
    flags = ["--env-id", "PandaReach-v3", "--her-strategy", strategy, "--her-k", "2", "--no-her-only-truncated",
             "--her-min-move", "0", "--checkpoint-freq", "100"]
    proc, run_dir = run_script(agent, TINY + flags, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = her_goal_steps(run_dir, 2)
    last = [s == T - 1 for _, s, T in found]
    if strategy == "final":
        assert all(last)
    elif strategy == "future":
        assert all(s >= t for t, s, _ in found) and not all(last)
    else:
        assert any(s < t for t, s, _ in found)


def test_her_final_valid_takes_the_goal_before_the_object_falls(agent, tmp_path):
    """--her-strategy final_valid on FetchSlide-v4 reaches B_ser: an episode whose puck fell off the table (z < 0.35)
    is relabelled with the puck's position at the first step below the edge, the others with the last step's."""
    flags = ["--env-id", "FetchSlide-v4", "--her-strategy", "final_valid", "--her-k", "1", "--no-her-only-truncated",
             "--her-min-move", "0", "--total-timesteps", "6000", "--random-steps", "6000", "--learning-starts", "6000",
             "--eval-freq", "6000", "--seed", "3"]  # 120 episodes of random actions: a few pucks fall off
    proc, run_dir = run_script(agent, TINY + flags, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = checkpoint(run_dir)
    b_ser, pos, fell = ckpt["parts"]["b_ser"], 0, 0
    obs, next_obs = b_ser["obs"].numpy(), b_ser["next_obs"].numpy()
    for _, T, _ in episodes(run_dir, ckpt["global_step"]):
        puck = next_obs[pos : pos + T, 3:6]  # Fetch's achieved goal: the object's position
        below = np.flatnonzero(puck[:, 2] < 0.35)
        s = below[0] if len(below) else T - 1
        fell += s < T - 1
        np.testing.assert_array_equal(obs[pos + T : pos + 2 * T, -3:], np.tile(puck[s], (T, 1)))  # k = 1
        pos += 2 * T
    assert pos == b_ser["size"]
    assert fell, "no puck fell off before its episode's last step: the test needs another --seed"


def test_bf16_changes_the_updates(agent, tmp_path):
    """--bf16 (with HiER and PER): the same seed trains with other losses than fp32 from the first update on."""
    first = []
    for flags in (["--bf16"], []):
        proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaPush-v3", "--hier", "--per", *flags], tmp_path,
                                   run_name=f"r{len(flags)}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        first.append(tb_events(run_dir)["losses/qf_loss"][0])
    (step_bf16, loss_bf16), (step_fp32, loss_fp32) = first
    assert step_bf16 == step_fp32 == 100 and loss_bf16 != loss_fp32
    assert loss_bf16 == pytest.approx(loss_fp32, rel=0.1)  # bf16 rounding, not another run


def test_same_seed_same_eval_csv(agent, tmp_path):
    """Everything is seeded: two runs with the same seed give the same eval.csv and the same trained weights;
    another seed gives other weights."""
    import torch

    args = TINY + ["--env-id", "PandaPush-v3", "--hier", "--per", "--ise", "self-paced", "--total-timesteps", "400",
                   "--eval-freq", "200", "--eval-episodes", "3", "--save-model"]
    outs, weights = [], []
    for i, seed in enumerate(["3", "3", "4"]):
        proc, run_dir = run_script(agent, args + ["--seed", seed], tmp_path, run_name=f"r{i}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        outs.append(read_eval(run_dir))
        model = [f for f in os.listdir(run_dir) if f.endswith(".cleanrl_model")][0]
        weights.append(torch.load(os.path.join(run_dir, model))[0])
    assert outs[0] == outs[1]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert not all(torch.equal(weights[0][k], weights[2][k]) for k in weights[0])


def actor_and_critic_steps(ckpt):
    state = ckpt["agent"]
    return [int(state[k]["state"][0]["step"]) for k in ("actor_optimizer", "q_optimizer")]


def alpha_tuned(run_dir, ckpt):  # --autotune: alpha = exp(log alpha) from 1, one Adam step (lr 1e-3) per update
    alphas = logged(run_dir, "losses/alpha")
    assert len(set(alphas)) == len(alphas) and abs(alphas[0] - 1) <= 0.03  # 25 updates by the first log
    assert int(ckpt["agent"]["a_optimizer"]["state"][0]["step"]) == ckpt["stats"]["n_updates"] > 0


def alpha_fixed(run_dir, ckpt):
    assert logged(run_dir, "losses/alpha") == pytest.approx([0.2] * 3) and ckpt["agent"]["a_optimizer"]["state"] == {}


def delayed_policy(run_dir, ckpt):  # --policy-frequency 3: the actor steps at updates 0, 3, 6, ...
    n = ckpt["stats"]["n_updates"]
    assert actor_and_critic_steps(ckpt) == [math.ceil(n / 3), n] and n > 0
    saved = json.load(open(os.path.join(run_dir, "args.json")))
    assert (saved["policy_noise"], saved["noise_clip"]) == (0.1, 0.3)


AGENT_FLAGS = {"sac_hier.py": [(["--autotune"], alpha_tuned), (["--alpha", "0.2"], alpha_fixed)],
               "td3_hier.py": [(["--policy-frequency", "3", "--policy-noise", "0.1", "--noise-clip", "0.3"],
                                delayed_policy)],
               "ddpg_hier.py": []}  # --exploration-noise: test_exploration_noise_is_added_to_the_policy_action


def test_agent_specific_flags(agent, tmp_path):
    if not AGENT_FLAGS[agent]:
        pytest.skip("tested below")
    for i, (flags, effect) in enumerate(AGENT_FLAGS[agent]):
        args = TINY + ["--env-id", "PandaPush-v3", "--checkpoint-freq", "100", *flags]
        proc, run_dir = run_script(agent, args, tmp_path, run_name=f"r{i}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert len(read_eval(run_dir)) == 3
        effect(run_dir, checkpoint(run_dir))


@pytest.mark.parametrize("script", ["td3_hier.py", "ddpg_hier.py"])
def test_exploration_noise_is_added_to_the_policy_action(script, tmp_path):
    """--exploration-noise 0.3 against 0: the same seed, so the same random steps (B_ser rows 0-99, without HER) and
    the same actor at step 101, whose action (row 100) differs by the noise alone."""
    acts = []
    for noise in ("0.3", "0"):
        args = TINY + ["--env-id", "PandaPush-v3", "--no-her", "--checkpoint-freq", "100", "--exploration-noise", noise]
        proc, run_dir = run_script(script, args, tmp_path, run_name=f"noise{noise}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        acts.append(checkpoint(run_dir)["parts"]["b_ser"]["act"].numpy())
    assert (acts[0][:100] == acts[1][:100]).all()
    assert 0 < np.abs(acts[0][100] - acts[1][100]).max() <= 1.5  # 0.3 x a normal draw, clipped to the bounds


def tb_scalars(run_dir, tag):
    return [value for _, value in tb_events(run_dir)[tag]]


def test_evaluation_never_sees_c_below_1(agent, tmp_path):
    """PandaPush at c = 0 puts the goal on the object: training episodes succeed at their first step. With
    Psi_high = 1 c never rises, yet evaluation (c = 1) sees the env's own, mostly unsolved, episodes."""
    args = TINY + ["--env-id", "PandaPush-v3", "--ise", "self-paced", "--ise-psi-high", "1.0", "--eval-episodes", "5"]
    proc, run_dir = run_script(agent, args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert set(tb_scalars(run_dir, "ise/c")) == {0.0}
    assert set(tb_scalars(run_dir, "charts/episodic_length")) == {1.0}
    assert all(float(r[3]) > 10 for r in read_eval(run_dir)[1:])  # eval episodes are not the c = 0 ones


def hier_size(stdout):
    """|B_hier| of the last progress line."""
    return int(re.findall(r"hier/buffer_size=(\d+)", stdout)[-1])


def test_eval_episodes_feed_b_hier(agent, tmp_path):
    """--hier-include-eval (default): every evaluation episode is offered to B_hier (lambda = -1000: all are
    stored). Training acts at random throughout, so the training episodes are the same in both runs, and the
    difference in |B_hier| is exactly the evaluation steps of eval.csv."""
    args = TINY + ["--env-id", "PandaPush-v3", "--random-steps", "300", "--eval-episodes", "2", "--hier",
                   "--hier-lambda-mode", "fix", "--hier-lambda-fix=-1000"]
    sizes, eval_steps = [], []
    for flag in ("--hier-include-eval", "--no-hier-include-eval"):
        proc, run_dir = run_script(agent, args + [flag], tmp_path, run_name=flag.lstrip("-"))
        assert proc.returncode == 0, proc.stderr[-3000:]
        sizes.append(hier_size(proc.stdout))
        eval_steps.append(sum(2 * float(r[3]) for r in read_eval(run_dir)[1:]))
    assert sizes[0] - sizes[1] == eval_steps[0] > 0


def test_success_ends_episode_on_fetch(agent, tmp_path):
    """FetchPush at c = 0 starts with the object on the goal: with --success-ends-episode (default) such an
    episode ends at its first step, as the authors' Fetch wrapper does; without, Fetch runs all 50 steps."""
    args = TINY + ["--env-id", "FetchPush-v4", "--ise", "self-paced", "--ise-psi-high", "1.0"]
    lengths = {}
    for flag in ("--success-ends-episode", "--no-success-ends-episode"):
        proc, run_dir = run_script(agent, args + [flag], tmp_path, run_name=flag.lstrip("-"))
        assert proc.returncode == 0, proc.stderr[-3000:]
        lengths[flag] = tb_scalars(run_dir, "charts/episodic_length")
    assert min(lengths["--success-ends-episode"]) == 1.0
    assert set(lengths["--no-success-ends-episode"]) == {50.0}
