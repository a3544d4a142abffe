"""Stable-Baselines3 SAC + HerReplayBuffer with sac_hier.py's hyperparameters: the reference of throughput.py.

    python benchmarks/sb3_sac_her.py --env-id PandaSlide-v3 --total-timesteps 3000 --log-freq 250 --threads 1

The hyperparameters are sac_hier.py's Args defaults (gamma resolved for the env), in SB3's names (hyperparameters()),
but for --learning-starts: SB3 acts at random until then, so it defaults to throughput.py's LEARNING_STARTS, where
throughput.py starts ours learning (sac_hier.py's own is 100). Prints ``global_step=N SPS=S`` every --log-freq steps.
"""

import argparse
import os
import sys
import time

import gymnasium as gym
import panda_gym  # noqa: F401  (registers the Panda envs)
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

sys.path.append(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root: the agents
from throughput import LEARNING_STARTS  # noqa: E402

from sac_hier import Args, open_envs  # noqa: E402  (the one source of the hyperparameters)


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


def hyperparameters(args):
    """SB3 SAC's keyword arguments for sac_hier.py's resolved Args (their gamma set), HER included."""
    if args.policy_lr != args.q_lr:
        raise ValueError(f"SB3's SAC has one learning rate: --policy-lr {args.policy_lr} and --q-lr {args.q_lr} differ")
    return {"learning_rate": args.policy_lr, "buffer_size": args.buffer_size, "batch_size": args.batch_size,
            "learning_starts": args.learning_starts, "tau": args.tau, "gamma": args.gamma,
            "train_freq": args.update_every, "gradient_steps": args.update_every,  # update_every updates each phase
            "ent_coef": "auto" if args.autotune else args.alpha, "seed": args.seed,
            "policy_kwargs": {"net_arch": {"pi": [args.hidden_dim] * 3, "qf": [args.hidden_dim] * 3}},
            "replay_buffer_class": HerReplayBuffer,
            "replay_buffer_kwargs": {"n_sampled_goal": args.her_k, "goal_selection_strategy": args.her_strategy}}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env-id", default="PandaSlide-v3")
    p.add_argument("--total-timesteps", type=int, default=3000)
    p.add_argument("--learning-starts", type=int, default=LEARNING_STARTS, help="random actions until then (SB3)")
    p.add_argument("--log-freq", type=int, default=250)
    p.add_argument("--threads", type=int, default=1)
    return p.parse_args(argv)


def main(argv=None):
    a = parse_args(argv)
    torch.set_num_threads(a.threads)
    env, eval_env, _, _, args = open_envs(Args(env_id=a.env_id, learning_starts=a.learning_starts))  # gamma resolved
    env.close()
    eval_env.close()
    model = SAC("MultiInputPolicy", gym.make(a.env_id), device="cpu", **hyperparameters(args))
    model.learn(total_timesteps=a.total_timesteps, callback=Progress(a.log_freq))


if __name__ == "__main__":
    main()
