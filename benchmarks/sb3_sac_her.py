"""Stable-Baselines3 SAC + HerReplayBuffer with sac_hier.py's hyperparameters: the reference of throughput.py.

    python benchmarks/sb3_sac_her.py --env-id PandaSlide-v3 --total-timesteps 3000 --log-freq 250 --threads 1

The hyperparameters are the dicts below. Prints ``global_step=N SPS=S`` every --log-freq env steps, as the scripts do.
"""

import argparse
import time

import gymnasium as gym
import panda_gym  # noqa: F401  (registers the Panda envs)
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback


class Progress(BaseCallback):
    def __init__(self, log_freq):
        super().__init__()
        self.log_freq, self.t = log_freq, time.time()

    def _on_step(self):
        if self.num_timesteps % self.log_freq == 0:
            now = time.time()
            print(f"global_step={self.num_timesteps} SPS={int(self.log_freq / (now - self.t))}", flush=True)
            self.t = now
        return True


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env-id", default="PandaSlide-v3")
    p.add_argument("--total-timesteps", type=int, default=3000)
    p.add_argument("--log-freq", type=int, default=250)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    her = {"n_sampled_goal": 4, "goal_selection_strategy": "final"}
    net = {"net_arch": {"pi": [256] * 3, "qf": [256] * 3}}
    hyper = {"learning_rate": 1e-3, "buffer_size": 1_000_000, "batch_size": 256, "learning_starts": 1000}
    hyper |= {"tau": 0.005, "gamma": 0.95, "train_freq": 50, "gradient_steps": 50, "ent_coef": 0.1, "seed": 1}
    buffer = {"replay_buffer_class": HerReplayBuffer, "replay_buffer_kwargs": her}
    model = SAC("MultiInputPolicy", gym.make(args.env_id), policy_kwargs=net, device="cpu", **hyper, **buffer)
    model.learn(total_timesteps=args.total_timesteps, callback=Progress(args.log_freq))
