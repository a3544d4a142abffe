"""Bad input exits non-zero with a message naming the flag, before any training starts (no run folder)."""
import os

import pytest

from conftest import run_script

CASES = [
    (["--env-id", "NoSuchEnv-v0"], "--env-id"),
    (["--env-id", "CartPole-v1"], "--env-id"),  # not a goal-conditioned env
    (["--hier-lambda-mode", "median"], "--hier-lambda-mode"),
    (["--hier-xi-mode", "random"], "--hier-xi-mode"),
    (["--ise", "reverse"], "--ise"),
    (["--her-strategy", "last"], "--her-strategy"),
    (["--hier-xi", "1.5"], "--hier-xi"),
    (["--hier-xi", "-0.1"], "--hier-xi"),
    (["--gamma", "1.2"], "--gamma"),
    (["--batch-size", "0"], "--batch-size"),
    (["--ise-delta", "0"], "--ise-delta"),
    (["--ise-psi-low", "0.9", "--ise-psi-high", "0.5"], "--ise-psi-low"),
    (["--env-id", "CartPole-v1", "--ise", "self-paced"], "--env-id"),
    (["--env-id", "HandReach-v3", "--ise", "self-paced"], "--ise"),  # a goal env without an E2H-ISE adapter
]


@pytest.mark.parametrize("argv,flag", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input_names_the_flag(agent, argv, flag, tmp_path):
    proc, run_dir = run_script(agent, argv, tmp_path, timeout=120)
    assert proc.returncode != 0
    assert flag in proc.stderr, proc.stderr[-2000:]
    assert not os.path.exists(os.path.join(run_dir, "eval.csv"))  # nothing was trained
