"""Learning test: with a fixed seed the agent + HER solves PandaReach-v3 (eval success >= 0.9) within 20k steps."""
import pytest
from conftest import read_eval, run_script

pytestmark = pytest.mark.slow  # real scripts on real envs, seconds to minutes each


@pytest.mark.parametrize("seed", ["1"])
def test_reach_is_learned_within_20k_steps(agent, seed, tmp_path):
    args = ["--env-id", "PandaReach-v3", "--seed", seed, "--total-timesteps", "20000", "--eval-freq", "2000",
            "--eval-episodes", "20", "--log-freq", "2000"]
    proc, run_dir = run_script(agent, args, tmp_path, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    curve = [(int(r[0]), float(r[1])) for r in read_eval(run_dir)[1:]]
    print(f"{agent} PandaReach-v3 seed {seed} eval success curve: {curve}")
    assert len(curve) == 10
    assert max(s for _, s in curve) >= 0.9, curve
