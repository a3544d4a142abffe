"""The agents' networks: SAC's log-probability is the exact change of variables of the tanh-squashed Gaussian; under
--bf16 the matmuls run in bf16 (outputs differ from fp32 by bf16 rounding), while what the losses, TD targets and
priorities are made of stays fp32, and the weights stay fp32."""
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


@pytest.mark.parametrize("shift", [0.0, 10.0])  # 10: most actions saturated (|x| > 7, where 1 - tanh^2 < 1e-6)
def test_sac_log_prob_is_the_change_of_variables(shift):
    module = load_agent("sac_hier.py")
    torch.manual_seed(0)
    actor = module.Actor(10, 3, 64, gym.spaces.Box(np.array([-2, -1, 0], np.float32), np.array([2, 1, 1], np.float32)))
    with torch.no_grad():
        actor.fc_mean.bias.add_(shift)
    x = torch.randn(512, 10)
    torch.manual_seed(1)
    action, log_prob, _ = actor.get_action(x)
    mean, log_std = actor(x)
    torch.manual_seed(1)
    x_t = mean + log_std.exp() * torch.randn_like(mean)  # the same pre-squash sample
    tanh, scale = torch.distributions.transforms.TanhTransform(), actor.action_scale
    expected = (torch.distributions.Normal(mean, log_std.exp()).log_prob(x_t) - tanh.log_abs_det_jacobian(x_t, None)
                - torch.log(scale)).sum(-1)
    assert torch.allclose(action, torch.tanh(x_t) * scale + actor.action_bias)
    assert torch.allclose(log_prob, expected, atol=1e-4, rtol=1e-5)
    assert shift == 0.0 or (x_t.abs() > 7).float().mean() > 0.5
    assert log_std.min() >= actor.LOG_STD_MIN and log_std.max() <= actor.LOG_STD_MAX == 2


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
