"""The agents' evaluate (Algorithm 1 lines 32-34) on a stub env and policy: what it offers B_hier."""
import numpy as np
import pytest
from conftest import AGENTS, load_agent

import buffers


class StubEnv:
    """A goal env whose episodes last 3 steps at reward -1 each, never a success."""

    def reset(self, seed=None):
        self.t = 0
        return self.obs(), {}

    def step(self, action):
        self.t += 1
        return self.obs(), -1.0, False, self.t == 3, {"is_success": 0.0}

    def obs(self):
        return {"observation": np.full(2, self.t, np.float32), "achieved_goal": np.zeros(2, np.float32),
                "desired_goal": np.ones(2, np.float32)}


class StubActor:
    def act(self, o, deterministic=False):
        return np.zeros(1, np.float32)


@pytest.mark.parametrize("script", AGENTS)
def test_evaluation_episodes_reach_b_hier_but_not_the_ama_window(script):
    """--hier-include-eval: evaluation episodes are offered to B_hier, but Eq. 3 averages training returns only."""
    evaluate = load_agent(script).evaluate
    b_hier = buffers.HighlightBuffer(100, 4, 1, total_timesteps=1000, lambda_mode="ama", ama_lambda0=-5.0, ama_w=2)
    episode = buffers.Episode(3, 2, 2, 1)
    result = evaluate(StubActor(), StubEnv(), 2, "is_success", np.random.default_rng(0), episode, b_hier, 10)
    assert result == (0.0, -3.0, 3.0)  # success rate, mean return, mean length
    assert len(b_hier) == 6  # both episodes stored: R = -3 > lambda_0 = -5
    assert len(b_hier.returns) == 0  # and the window still waits for w training returns
    assert b_hier.lam == -5.0
