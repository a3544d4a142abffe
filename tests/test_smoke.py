"""Smoke tests: the real scripts on the real envs of each family, with tiny budgets, as subprocesses."""
import json
import os
import re

import pytest
from conftest import TINY, read_eval, run_script

pytestmark = pytest.mark.slow  # real scripts on real envs, seconds to minutes each

FAMILIES = ["PandaSlide-v3", "FetchSlide-v4", "PointMaze-S-v3"]
ISE_MODES = ["predefined", "self-paced", "control", "control-adaptive"]
TB_TAGS = ["eval/success_rate", "eval/mean_return", "charts/episodic_return", "charts/success_rate", "charts/SPS",
           "losses/qf_loss", "losses/actor_loss", "hier/lambda", "hier/xi", "hier/buffer_size", "ise/c", "per/beta"]


def tb_tags(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir)
    acc.Reload()
    return set(acc.Tags()["scalars"])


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


@pytest.mark.parametrize("flags", [
    ["--no-her"],
    ["--her-strategy", "future", "--her-k", "2"],
    ["--her-strategy", "episode"],
    ["--hier", "--hier-lambda-mode", "fix", "--hier-lambda-fix", "-45"],
    ["--hier", "--hier-lambda-mode", "ama", "--hier-ama-w", "2"],
    ["--hier", "--hier-lambda-profile", "sqrt", "--hier-xi-mode", "prioritized"],
    ["--hier", "--no-her", "--per", "--hier-xi-mode", "fix", "--hier-xi", "0.25"],
    ["--no-her-only-truncated", "--her-min-move", "0"],  # the authors' HER filters off
    ["--hier", "--no-hier-include-eval", "--per", "--per-beta-z-sat", "1.0"],
    ["--hier", "--per", "--bf16"],
])
def test_component_flags(agent, flags, tmp_path):
    proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaPush-v3", *flags], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(read_eval(run_dir)) == 3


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


AGENT_FLAGS = {"sac_hier.py": [["--autotune"], ["--alpha", "0.2"]],
               "td3_hier.py": [["--policy-frequency", "3", "--policy-noise", "0.1", "--noise-clip", "0.3"]],
               "ddpg_hier.py": [["--exploration-noise", "0.3"]]}


def test_agent_specific_flags(agent, tmp_path):
    for i, flags in enumerate(AGENT_FLAGS[agent]):
        proc, run_dir = run_script(agent, TINY + ["--env-id", "PandaPush-v3", *flags], tmp_path, run_name=f"r{i}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert len(read_eval(run_dir)) == 3


def tb_scalars(run_dir, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return [e.value for e in acc.Scalars(tag)]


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
