"""benchmarks/throughput.py's floor: the matrix products it times are those of one SAC update per env step."""
import pytest
from conftest import load_benchmark

throughput = load_benchmark("throughput")


def test_macs_of_each_product_kind():
    assert throughput._macs(((256, 24), (24, 256))) == 256 * 24 * 256  # mm
    assert throughput._macs(((256,), (1, 256), (256, 3))) == 256 * 3  # addmm: bias, input, weight
    assert throughput._macs(((2, 1, 256), (2, 256, 24), (2, 24, 256))) == 2 * 256 * 24 * 256  # baddbmm


@pytest.mark.slow
def test_recorded_products_are_one_sac_update_and_one_acting_pass_per_step():
    batch, obs, act, hidden = 256, 18 + 3, 3, 256  # PandaSlide-v3: observation 18, goal 3, action 3
    critic = (obs + act) * hidden + 2 * hidden * hidden + hidden  # multiply-adds per row, one critic
    actor = obs * hidden + 2 * hidden * hidden + 2 * hidden * act  # 3 hidden layers, the mean and log std heads
    update = (actor + 2 * critic  # target: next action, both target critics
              + 2 * critic + 2 * critic + 2 * critic - 2 * (obs + act) * hidden  # critics: forward, dW, dX (not x)
              + actor + 2 * critic + 2 * critic  # actor loss: forward, critics forward and dX (weights detached)
              + actor + actor - obs * hidden)  # actor: dW, dX (not the observation's)
    acting = actor * (1 + 50 / 400)  # one pass per step, and the final evaluation episode's 50 over 400 steps
    flops = sum(n * 2 * throughput._macs(shapes) for (_, shapes, _), n in throughput.record_gemms(400).items())
    assert flops == pytest.approx(2 * (batch * update + acting), rel=1e-9)
