"""The agents' networks under --bf16: the matmuls run in bf16 (outputs differ from fp32 by bf16 rounding), while
what the losses, TD targets and priorities are made of stays fp32, and the weights stay fp32."""
import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import load_agent

CRITIC = {"sac_hier.py": "SoftQNetwork", "td3_hier.py": "QNetwork", "ddpg_hier.py": "QNetwork"}


def actor_outputs(module, agent, x):
    space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    if agent == "sac_hier.py":
        torch.manual_seed(0)
        return list(module.Actor(10, 3, 64, space)(x))  # mean, log_std
    torch.manual_seed(0)
    return [module.Actor(10, 3, 64, space, 0.1)(x)]


def test_bf16_autocast_matmuls_with_fp32_outputs(agent):
    module = load_agent(agent)
    torch.manual_seed(0)
    qf = getattr(module, CRITIC[agent])(10, 3, 64)
    x, a = torch.randn(32, 10), torch.rand(32, 3) * 2 - 1
    q32, pi32 = qf(x, a), actor_outputs(module, agent, x)
    with torch.autocast("cpu", torch.bfloat16):
        q16, pi16 = qf(x, a), actor_outputs(module, agent, x)
    for lo, hi in [(q16, q32), *zip(pi16, pi32)]:
        assert lo.dtype == torch.float32 and lo.shape == hi.shape
        assert not torch.equal(lo, hi)  # bf16 matmuls ran
        assert torch.allclose(lo, hi, atol=0.05, rtol=0.05)  # bf16 rounding only
    assert all(p.dtype == torch.float32 for p in qf.parameters())


@pytest.mark.parametrize("detach", [False, True])
def test_critic_detach_keeps_gradients_off_the_weights(agent, detach):
    module = load_agent(agent)
    qf = getattr(module, CRITIC[agent])(10, 3, 16)
    a = torch.zeros(4, 3, requires_grad=True)
    qf(torch.randn(4, 10), a, detach=detach).sum().backward()
    assert a.grad is not None and a.grad.abs().sum() > 0  # the action always gets its gradient
    assert all((p.grad is None) == detach for p in qf.parameters())
