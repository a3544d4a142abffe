# SAC + HiER / HiER+ (highlight experience replay + E2H-ISE curriculum), CleanRL style, one file.
# Paper: Horváth et al., "HiER: Highlight Experience Replay for Boosting Off-Policy Reinforcement
# Learning Agents", IEEE Access 2024. The training loop below is Algorithm 1 (HiER+), line by line.
#   python sac_hier.py --env-id PandaSlide-v3 --hier --ise self-paced      # HiER+ [HER]
import csv
import fcntl
import itertools
import json
import os
import pickle
import random
import re
import signal
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from importlib.util import find_spec
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import tyro
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

import buffers
import curriculum

ALGO = "sac"  # written into args.json and checkpoints


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]  # the name of this experiment
    seed: int = 1  # seed of the experiment (python, numpy, torch, envs, action spaces)
    torch_deterministic: bool = True  # if toggled, `torch.backends.cudnn.deterministic=True`
    cuda: bool = False  # if toggled, train on the GPU when one is available
    threads: int = 0  # torch CPU threads (0: the cores that other processes leave idle, re-read each update phase)
    bf16: bool = False  # bf16 autocast of the update's matmuls (CPU AMX, GPU); fp32 weights, losses, targets
    track: bool = False  # if toggled, this experiment will be tracked with Weights and Biases
    wandb_project_name: str = "hier"  # the wandb's project name
    wandb_entity: Optional[str] = None  # the entity (team) of wandb's project
    capture_video: bool = False  # capture videos of the evaluation episodes into videos/{run_name} (needs moviepy)
    save_model: bool = False  # whether to save the model into `runs/{run_name}`
    runs_dir: str = "runs"  # the folder that holds the run folders
    run_name: Optional[str] = None  # the run folder's name (None: {env_id}__{exp_name}__{seed}__{unix time})
    checkpoint_freq: int = 50_000  # env steps between checkpoints at episode ends (0: only at the end and on signals)
    resume: Optional[str] = None  # a checkpoint.pt to continue, with its saved configuration, in its run folder
    eval_only: bool = False  # with --resume: only evaluate its policy (--eval-episodes, c = 1); writes no run file
    progress_bar: bool = sys.stderr.isatty()  # a bar on stderr: steps, SPS, eval success, ETA (on if stderr is a tty)

    # Algorithm specific arguments
    env_id: str = "PandaSlide-v3"  # the id of the goal-conditioned environment
    success_ends_episode: bool = True  # a success ends the episode, on every family (Fetch too; authors' runs)
    total_timesteps: int = 500_000  # total env steps of the experiment (T_total)
    stop_at: Optional[int] = None  # end the run after this env step and its evaluation (schedules span T_total)
    buffer_size: int = 1_000_000  # the capacity of the standard replay buffer B_ser
    gamma: Optional[float] = None  # the discount factor gamma (None: 0.95, or 1.0 on PointMaze as in the paper)
    tau: float = 0.005  # target network polyak coefficient
    batch_size: int = 256  # the batch size n of each update (B_ser part + B_hier part)
    random_steps: int = 1000  # env steps of uniform-random actions before the policy acts (authors: start_steps)
    learning_starts: int = 100  # env step from which gradient updates run (authors: update_after)
    update_every: int = 50  # env steps between update phases; each phase does `update_every` gradient updates
    policy_lr: float = 1e-3  # the learning rate of the policy network optimizer
    q_lr: float = 1e-3  # the learning rate of the Q network optimizer
    hidden_dim: int = 256  # width of the 3 hidden layers of the actor and each critic
    alpha: float = 0.1  # SAC entropy regularisation coefficient (paper: 0.1, fixed)
    autotune: bool = False  # automatic tuning of the entropy coefficient (target entropy -|A|)
    eval_freq: int = 10_000  # env steps between evaluations, and one at the end (separate env, unchanged mu_0: c = 1)
    eval_episodes: int = 100  # deterministic episodes per evaluation
    log_freq: int = 1000  # env steps between progress prints and SPS / loss logs

    # HER: hindsight experience replay (Algorithm 1 line 14)
    her: bool = True  # add k relabelled (virtual) transitions per real one to B_ser at episode end
    # HER goal selection strategy; final_valid (Fetch, the authors' FetchSlide runs): before the object falls off
    her_strategy: Literal["final", "final_valid", "future", "episode"] = "final"
    her_k: int = 4  # virtual transitions per real transition (k)
    her_only_truncated: bool = True  # relabel only episodes cut by the time limit, not successes (authors' runs)
    her_min_move: float = 0.01  # relabel only if the achieved goal moved more in x-y (0: always; authors' runs)

    # PER: prioritized experience replay of B_ser (Algorithm 1 line 28)
    per: bool = False  # sample B_ser proportionally to |TD| (sum tree)
    per_alpha: float = 0.6  # PER priority exponent alpha
    per_beta0: float = 0.4  # PER importance-sampling exponent beta at t = 0, annealed linearly to 1
    per_beta_z_sat: float = 0.8  # share of total timesteps after which PER beta = 1 (authors' runs)
    per_eps: float = 1e-6  # PER priority offset epsilon

    # HiER: highlight experience replay (Section IV-A)
    hier: bool = False  # store episodes with return R > lambda in a second buffer B_hier and sample from both
    hier_buffer_size: int = 1_000_000  # the capacity of the highlight buffer B_hier
    hier_lambda_mode: Literal["fix", "predefined", "ama"] = "predefined"  # lambda: fix, Eq. 2 or Eq. 3
    hier_lambda_fix: float = -20.0  # Z_lambda: the constant lambda of the fix mode
    hier_lambda_start: Optional[float] = None  # Eq. 2 at t = 0 (None: -50 on Panda, -100 on Fetch/mazes, else -H)
    hier_lambda_end: Optional[float] = None  # predefined lambda after saturation (None: -10, -H/5 on other envs)
    hier_lambda_z_sat: float = 0.8  # z_sat of Eq. 2: share of total timesteps after which lambda saturates
    hier_lambda_profile: Literal["linear", "sqrt", "quad"] = "linear"  # profile of the predefined lambda
    hier_ama_lambda0: Optional[float] = None  # lambda_0 of Eq. 3, used until w returns are seen (None: -H)
    hier_ama_lambda_max: Optional[float] = None  # lambda_max of Eq. 3 (None: -H/5)
    hier_ama_m: float = 10.0  # M of Eq. 3: constant shift over the mean return
    hier_ama_w: int = 20  # w of Eq. 3: window of training episode returns
    hier_xi_mode: Optional[Literal["fix", "prioritized"]] = None  # xi: fix or Eq. 4 (None: Eq. 4 with --per, else fix)
    hier_xi: float = 0.5  # Z_xi: share of the batch sampled from B_hier (fix mode, and the start of prioritized)
    hier_xi_alpha: float = 0.95  # alpha_p of Eq. 4: how much prioritization is used
    hier_xi_min: float = 0.1  # lower clip of the prioritized xi
    hier_xi_max: float = 0.9  # upper clip of the prioritized xi
    hier_include_eval: bool = True  # offer evaluation episodes to B_hier too, never to B_ser (authors' runs)

    # E2H-ISE: easy-to-hard initial state entropy curriculum (Section IV-B); HiER+ = HiER + ISE
    ise: Literal["none", "predefined", "self-paced", "control", "control-adaptive"] = "none"  # c schedule of mu_0
    ise_z_sat: float = 0.8  # predefined c: share of total timesteps after which c = 1
    ise_profile: Literal["linear", "sqrt", "quad"] = "linear"  # predefined c: profile
    ise_w: int = 20  # w: window of training successes (self-paced, control)
    ise_psi_low: float = 0.2  # Psi_low of Eq. 5 (self-paced)
    ise_psi_high: float = 0.8  # Psi_high of Eq. 5 (self-paced)
    ise_delta: Optional[float] = None  # delta: step of c (None: 0.05 self-paced, 0.01 control and control-adaptive)
    ise_psi: float = 0.8  # psi of Eq. 6: target training success rate (control)
    ise_psi_shift: float = 0.2  # Delta of Eq. 7: shift over the mean eval success rate (control-adaptive)
    ise_psi_max: float = 0.9  # psi_max of Eq. 7 (control-adaptive)
    ise_eval_w: int = 3  # control-adaptive: number of last eval success rates averaged in Eq. 7

    def __post_init__(self):  # bad input exits naming the flag, before anything starts (check_args, after the loop)
        check_args(self, ((">= 0", lambda v: v >= 0, "alpha"),))  # and the agent's own rules


def make_env(args, evaluation=False, video_dir=None):
    """The training env (E2H-ISE wraps it), or the separate evaluation env (c = 1) recording into video_dir."""
    if evaluation:
        return curriculum.make_env(args.env_id, args.seed + 1, args.success_ends_episode, video_dir=video_dir)
    return curriculum.make_env(args.env_id, args.seed, args.success_ends_episode, ise=args.ise != "none")


class SoftQNetwork(nn.Module):
    """The twin critics Q_1, Q_2 as one network: weights stacked on a leading axis, one batched matmul per layer."""

    def __init__(self, obs_dim, act_dim, hidden_dim, n_critics=2):
        super().__init__()
        sizes = [obs_dim + act_dim, hidden_dim, hidden_dim, hidden_dim, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / np.sqrt(fan_in)  # the init of nn.Linear
            self.weights.append(nn.Parameter(torch.empty(n_critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x, a, detach=False):
        """Q values of shape (n_critics, batch). detach=True: no gradient into the critic's weights."""
        h = torch.cat([x, a], -1).unsqueeze(0).expand(len(self.weights[0]), -1, -1)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b.detach(), h, w.detach()) if detach else torch.baddbmm(b, h, w)
            h = torch.relu(h) if i < len(self.weights) - 1 else h
        return h.squeeze(-1).float()  # q[i] is critic i; fp32 under --bf16 too


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy pi(a | s, g), as in the authors' code (log std clamped, exact log-det)."""
    LOG_STD_MIN, LOG_STD_MAX = -20, 2

    def __init__(self, obs_dim, act_dim, hidden_dim, action_space):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, hidden_dim),
                                 nn.ReLU(), nn.Linear(hidden_dim, hidden_dim), nn.ReLU())  # 3 hidden layers
        self.fc_mean = nn.Linear(hidden_dim, act_dim)
        self.fc_logstd = nn.Linear(hidden_dim, act_dim)
        high, low = action_space.high, action_space.low
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x):
        h = self.net(x)
        return self.fc_mean(h).float(), torch.clamp(self.fc_logstd(h).float(), self.LOG_STD_MIN, self.LOG_STD_MAX)

    def get_action(self, x):
        """(sampled action, its log-probability, deterministic action)."""
        mean, log_std = self(x)
        std = log_std.exp()
        x_t = mean + std * torch.randn_like(mean)  # reparameterization trick
        y_t = torch.tanh(x_t)
        action = y_t * self.action_scale + self.action_bias
        # log N(x_t; mean, std) minus the log-det of the tanh squashing (exact and stable for saturated actions:
        # log(1 - tanh(x)^2) = 2 (log 2 - x - softplus(-2x))) and of the scaling
        log_prob = -0.5 * ((x_t - mean) / std).pow(2) - log_std - 0.5 * np.log(2 * np.pi)
        log_prob = log_prob - 2 * (np.log(2) - x_t - nn.functional.softplus(-2 * x_t)) - torch.log(self.action_scale)
        return action, log_prob.sum(-1), torch.tanh(mean) * self.action_scale + self.action_bias

    @torch.no_grad()
    def act(self, o, deterministic=False):
        """The env action for one observation: a sample, or the mean action for evaluation."""
        x = torch.as_tensor(np.concatenate([o["observation"], o["desired_goal"]]), dtype=torch.float32,
                            device=self.action_bias.device)  # the input: concat(observation, desired_goal)
        action, _, mean_action = self.get_action(x.unsqueeze(0))
        return (mean_action if deterministic else action)[0].cpu().numpy()


def main():
    args, ckpt = parse_args()  # with --resume, the checkpoint's configuration (the run machinery, after the loop)
    # H: the horizon; the goal env's functions: HER's relabelled reward and terminated flag, success, off the table
    env, eval_env, (compute_reward, compute_terminated, success_key, off_table), H, args = open_envs(args)

    # ALGO LOGIC: the components (Algorithm 1 lines 1-5): the c schedule, B_ser, B_hier, the episode buffer E
    goal_dim, act_dim = env.observation_space["desired_goal"].shape[0], env.action_space.shape[0]
    obs_dim = env.observation_space["observation"].shape[0] + goal_dim  # the networks' input: observation, goal
    try:
        ise = curriculum.ISECurriculum(args.ise, args.total_timesteps, z_sat=args.ise_z_sat, profile=args.ise_profile,
                                       psi_low=args.ise_psi_low, psi_high=args.ise_psi_high, delta=args.ise_delta,
                                       w=args.ise_w, psi=args.ise_psi, psi_shift=args.ise_psi_shift,
                                       psi_max=args.ise_psi_max, eval_w=args.ise_eval_w)  # c of mu_0
        b_ser = (buffers.PrioritizedReplayBuffer(args.buffer_size, obs_dim, act_dim, args.per_alpha, args.per_eps)
                 if args.per else buffers.ReplayBuffer(args.buffer_size, obs_dim, act_dim))  # B_ser
        b_hier = buffers.HighlightBuffer(
            args.hier_buffer_size, obs_dim, act_dim, total_timesteps=args.total_timesteps,
            lambda_mode=args.hier_lambda_mode, lambda_fix=args.hier_lambda_fix, lambda_start=args.hier_lambda_start,
            lambda_end=args.hier_lambda_end, lambda_z_sat=args.hier_lambda_z_sat,
            lambda_profile=args.hier_lambda_profile, ama_lambda0=args.hier_ama_lambda0,
            ama_lambda_max=args.hier_ama_lambda_max, ama_m=args.hier_ama_m, ama_w=args.hier_ama_w,
            xi_mode=args.hier_xi_mode, xi=args.hier_xi, xi_alpha=args.hier_xi_alpha, xi_min=args.hier_xi_min,
            xi_max=args.hier_xi_max) if args.hier else None  # B_hier
    except ValueError as e:
        sys.exit(f"error: {e}")
    episode, eval_episode = [buffers.Episode(H, obs_dim - goal_dim, goal_dim, act_dim) for _ in range(2)]  # E; eval's

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    threads, cpu_reading = idle_cores()  # --threads 0: the cores other processes leave idle (same weights)
    torch.set_num_threads(args.threads or threads)
    torch.set_flush_denormal(True)  # denormal floats slow the ReLU backward on CPU ~10x
    rng = np.random.default_rng(args.seed)  # replay sampling and HER goals
    rngs = {"replay": rng, "reset": np.random.default_rng([args.seed, 1]),
            "eval": np.random.default_rng([args.seed, 2])}
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    # ALGO LOGIC: initialize agent here (Algorithm 1 lines 1-5)
    actor = Actor(obs_dim, act_dim, args.hidden_dim, env.action_space).to(device)
    qf = SoftQNetwork(obs_dim, act_dim, args.hidden_dim).to(device)
    qf_target = SoftQNetwork(obs_dim, act_dim, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=True)  # one fused kernel per step
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr, fused=True)
    log_alpha = nn.Parameter(torch.zeros(1, device=device))
    a_optimizer = torch.optim.Adam([log_alpha], lr=args.q_lr)
    agent = {"actor": actor, "qf": qf, "qf_target": qf_target, "q_optimizer": q_optimizer,
             "actor_optimizer": actor_optimizer, "log_alpha": nn.ParameterList([log_alpha]), "a_optimizer": a_optimizer}
    targets, sources = list(qf_target.parameters()), list(qf.parameters())
    stats = {"ep_count": 0, "n_updates": 0, "best_eval": None, "last_eval": None}  # counters; checkpoints hold them

    def update(data):  # data: obs, act, rew, next_obs, term, PER weights
        """One SAC update on a mixed batch D = D_ser + D_hier (Algorithm 1 line 27). Returns |TD| per row
        (the twin critics' mean, for PER and the prioritized xi) and the losses."""
        obs, act, rew, next_obs, term, weights = data
        alpha = log_alpha.exp().detach() if args.autotune else args.alpha
        with torch.no_grad():
            next_act, next_log_pi, _ = actor.get_action(next_obs)
            min_q_next = qf_target(next_obs, next_act).min(0).values - alpha * next_log_pi
            target_q = rew + (1.0 - term) * args.gamma * min_q_next  # truncation bootstraps, termination does not
        q = qf(obs, act)
        td = q - target_q
        qf_loss = (weights * td.pow(2)).mean(1).sum()  # MSE of Q_1 plus MSE of Q_2, PER IS-weighted
        q_optimizer.zero_grad(set_to_none=True)
        qf_loss.backward()
        q_optimizer.step()

        pi, log_pi, _ = actor.get_action(obs)
        min_q_pi = qf(obs, pi, detach=True).min(0).values  # the critic's weights get no gradient here
        actor_loss = (alpha * log_pi - min_q_pi).mean()
        actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        actor_optimizer.step()
        if args.autotune:
            alpha_loss = -(log_alpha.exp() * (log_pi.detach() - act_dim)).mean()  # target entropy -|A|
            a_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            a_optimizer.step()

        with torch.no_grad():  # polyak averaging of the target critics
            torch._foreach_lerp_(targets, sources, args.tau)
        return td.detach().abs().mean(0), {"qf_loss": qf_loss.detach(), "actor_loss": actor_loss.detach(),
                                           "qf_values": q.detach().mean(), "log_pi": log_pi.detach().mean(),
                                           "alpha": torch.as_tensor(alpha)}

    # TRY NOT TO MODIFY: --eval-only watches the checkpoint's policy; a run starts its folder, logs and signals
    if args.eval_only:
        sys.exit(eval_only(args, ckpt, actor, eval_env, success_key, rngs["eval"], eval_episode))
    run = Run(args, ckpt, H)
    parts = {"b_ser": b_ser, "b_hier": b_hier, "episode": episode, "ise": ise}
    env, eval_env = run.start(env, eval_env, rngs, agent, parts, stats)  # with --resume: the checkpoint's state

    # TRY NOT TO MODIFY: start the game
    need_reset, losses, beta = True, None, args.per_beta0
    last_step = args.total_timesteps if args.stop_at is None else args.stop_at  # --stop-at cuts the run
    for global_step in range(run.start_step, last_step + 1):
        if need_reset:  # Algorithm 1 lines 6 and 21: s <- mu_0(c_j)
            if args.ise != "none":
                env.set_c(ise.c)
            o, _ = env.reset(seed=int(rngs["reset"].integers(2**31)))  # panda-gym reseeds from OS entropy on None
            need_reset = False

        # ALGO LOGIC: collect data (Algorithm 1 lines 8-11)
        if global_step <= args.random_steps:
            action = env.action_space.sample()
        else:
            action = actor.act(o)
        next_o, reward, terminated, truncated, info = env.step(action)
        episode.add(o["observation"], o["achieved_goal"], o["desired_goal"], action, reward,
                    next_o["observation"], next_o["achieved_goal"], terminated)
        o = next_o

        if terminated or truncated:  # Algorithm 1 lines 12-22
            real = episode.transitions()
            b_ser.add(*real)  # line 13
            # line 14; authors' protocol: only episodes cut by the time limit, only if the achieved goal moved
            if args.her and episode.her_eligible(truncated, args.her_only_truncated, args.her_min_move):
                b_ser.add(*episode.her_transitions(args.her_strategy, args.her_k, rng, compute_reward,
                                                   compute_terminated, off_table))
            if b_hier is not None:  # lines 15-18: store E in B_hier if lambda_j < R
                b_hier.store_episode(real, episode.ret, global_step)
            success = bool(info[success_key])
            run.log_episode(global_step, episode.ret, len(episode), success)
            ise.update(success, global_step)  # line 19: update c_j (applied at the reset)
            episode.clear()  # line 20
            need_reset = True

        # ALGO LOGIC: training (Algorithm 1 lines 23-31)
        if global_step >= args.learning_starts and global_step % args.update_every == 0 and len(b_ser) > 0:
            t_sat = args.per_beta_z_sat * args.total_timesteps  # PER beta: beta0 -> 1 linearly until t_sat
            beta = args.per_beta0 + (1 - args.per_beta0) * min(1.0, global_step / t_sat)
            finite = torch.ones((), dtype=torch.bool, device=device)
            if not args.threads:  # two runs, or a busy process, on these cores: fewer threads
                threads, cpu_reading = idle_cores(cpu_reading)
                if threads != torch.get_num_threads():  # torch's call also drops oneDNN's caches
                    torch.set_num_threads(threads)
            for _ in range(args.update_every):
                batch, n_ser = buffers.sample_mixed(b_ser, b_hier, args.batch_size, rng, beta)  # lines 24-26
                with torch.autocast(device.type, torch.bfloat16, enabled=args.bf16):  # --bf16: the matmuls only
                    td_abs, losses = update([torch.as_tensor(x, device=device) for x in batch[:6]])  # line 27
                stats["n_updates"] += 1
                finite &= torch.isfinite(torch.stack([losses[k] for k in ("qf_loss", "actor_loss", "qf_values")])).all()
                if args.per or (b_hier is not None and b_hier.xi_mode == "prioritized"):  # lines 28-30
                    buffers.update_priorities(b_ser, b_hier, batch, n_ser, td_abs.cpu().numpy())
            if not finite:  # one host sync per update phase
                bad = [k for k, v in losses.items() if not torch.isfinite(v)] or ["a loss of this update phase"]
                sys.exit(f"error: non-finite {', '.join(bad)} by global_step={global_step}; the last checkpoint stays")

        if global_step % args.eval_freq == 0 or global_step == last_step:  # Algorithm 1 lines 32-34; the end
            results = evaluate(actor, eval_env, args.eval_episodes, success_key, rngs["eval"], eval_episode,
                               b_hier if args.hier_include_eval else None, global_step)
            ise.record_eval(results[0])  # the success rate
            run.log_eval(global_step, results)

        if global_step % args.log_freq == 0:
            scalars = {"ise/c": ise.c}
            if args.per:
                scalars["per/beta"] = beta
            scalars.update({f"losses/{k}": v.item() for k, v in (losses or {}).items()})
            if b_hier is not None:  # admitted_share: of all episodes offered to B_hier so far, the share it stored
                scalars.update({"hier/lambda": b_hier.lam, "hier/xi": b_hier.xi, "hier/buffer_size": len(b_hier),
                                "hier/admitted_share": b_hier.admitted / max(b_hier.offered, 1)})
            run.log(global_step, scalars)

        # TRY NOT TO MODIFY: a checkpoint at an episode end, then fresh envs (as a resumed run has)
        env, eval_env = run.end_step(global_step, need_reset, env, eval_env)
    run.finish(last_step, env, eval_env)


def evaluate(actor, eval_env, n_episodes, success_key, rng, episode, b_hier=None, global_step=0):
    """Deterministic episodes on the c = 1 env (Algorithm 1 lines 32-34); success: the last step's. Given b_hier
    (authors' protocol), each episode, recorded in the spare buffer `episode`, is offered to B_hier (lambda test)."""
    results = []  # (success, return, length) per episode
    for _ in range(n_episodes):
        o, _ = eval_env.reset(seed=int(rng.integers(2**31)))
        done = False
        while not done:
            action = actor.act(o, deterministic=True)
            next_o, r, terminated, truncated, info = eval_env.step(action)
            episode.add(o["observation"], o["achieved_goal"], o["desired_goal"], action, r,
                        next_o["observation"], next_o["achieved_goal"], terminated)
            o, done = next_o, terminated or truncated
        if b_hier is not None:
            b_hier.store_episode(episode.transitions(), episode.ret, global_step, training=False)  # lambda < R
        results.append((float(info[success_key]), episode.ret, len(episode)))
        episode.clear()
    return tuple(float(x) for x in np.mean(results, axis=0))


# TRY NOT TO MODIFY: the run machinery, the same in the three agent files: --resume's configuration, --eval-only,
# the run folder and its lock, TensorBoard, eval.csv and summary.json, checkpoints, signals
def check_args(args, agent_rules):
    """Bad input exits naming the flag, before anything starts (each component checks its own parameters)."""
    rules = ((">= 1", lambda v: v >= 1, "total_timesteps batch_size buffer_size hier_buffer_size update_every "
              "eval_freq eval_episodes her_k hidden_dim log_freq"), ("> 0", lambda v: v > 0, "policy_lr q_lr"),
             (">= 0", lambda v: v >= 0, "learning_starts random_steps checkpoint_freq her_min_move"),
             ("in [0, 1]", lambda v: v is None or 0 <= v <= 1, "gamma tau per_beta0"),
             ("in (0, 1]", lambda v: 0 < v <= 1, "per_beta_z_sat"), *agent_rules)
    bad = [f"--{k.replace('_', '-')} must be {rule}, got {getattr(args, k)}"
           for rule, ok, keys in rules for k in keys.split() if not ok(getattr(args, k))]
    bad += [f"--{k.replace('_', '-')} needs {m} (pip install {m})"
            for k, m in (("capture_video", "moviepy"), ("track", "wandb")) if getattr(args, k) and not find_spec(m)]
    curriculum.register_paper_mazes()
    bad += [message for failed, message in (
        (args.env_id not in gym.registry, f"--env-id {args.env_id!r} is not a registered environment (e.g. "
         "PandaSlide-v3, FetchSlide-v4, PointMaze-S-v3, PointMaze-Wall-v3)"),
        (args.stop_at is not None and not 1 <= args.stop_at <= args.total_timesteps,
         f"--stop-at must be in [1, --total-timesteps {args.total_timesteps}], got {args.stop_at}"),
        (args.eval_only and args.resume is None,
         "--eval-only needs --resume <checkpoint.pt>: the run whose policy it evaluates")) if failed]
    if bad:
        sys.exit("error: " + "\nerror: ".join(bad))


# the flags that --resume lets change: placement, logging, where a run ends
MAY_CHANGE_ON_RESUME = ("resume eval_only checkpoint_freq runs_dir run_name threads cuda track wandb_project_name "
                        "wandb_entity capture_video save_model log_freq progress_bar stop_at").split()


def idle_cores(before=None):
    """The torch threads for --threads 0: the cores this process may use, less those that other processes kept busy
    since the reading `before` (None: all the cores), at least 1; and the new reading. Linux's /proc/stat counts
    the busy time of each core; elsewhere it is all the cores."""
    cores = sorted(os.sched_getaffinity(0))
    try:
        with open("/proc/stat") as f:
            ticks = {line.split()[0]: [int(x) for x in line.split()[1:9]] for line in f if line.startswith("cpu")}
        per_core = [ticks[f"cpu{c}"] for c in cores]  # user nice system idle iowait irq softirq steal
        busy = sum(sum(t) - t[3] - t[4] for t in per_core)  # all but idle and iowait
    except (OSError, KeyError, ValueError):
        return len(cores), None
    now = (time.monotonic(), busy / os.sysconf("SC_CLK_TCK"), time.process_time())  # wall, all busy, ours (s)
    if before is None:
        return len(cores), now
    others = (now[1] - before[1] - (now[2] - before[2])) / max(now[0] - before[0], 1e-3)  # cores busy, not by us
    return max(1, len(cores) - round(others)), now


def parse_args():
    """The flags, and the checkpoint of --resume (None without): its saved configuration with the flags given now on
    top of it, refused where they change more than placement or logging."""
    args = tyro.cli(Args)
    if not args.resume:
        return args, None
    refused = f"error: --resume {args.resume!r}"
    try:  # weights_only: tensors and plain data; a file holding any other pickled object is refused unread
        ckpt = torch.load(args.resume, map_location="cpu", weights_only=True)
        if ckpt["args"]["algo"] != ALGO:
            sys.exit(f"{refused}: written by {ckpt['args']['algo']}_hier.py, not {ALGO}_hier.py")
        # a flag newer than the checkpoint (--stop-at) takes its default
        saved = Args(**{f.name: ckpt["args"][f.name] for f in fields(Args) if f.name in ckpt["args"]})
    except Exception as e:  # truncated, foreign, or holding objects (torch's message names them)
        objects = ", ".join(re.findall(r"GLOBAL ([\w.]+)", str(e)))
        if objects:
            sys.exit(f"{refused} holds objects other than tensors and plain data ({objects}): refused, "
                     "nothing in it ran")
        reason = type(e).__name__ if isinstance(e, pickle.UnpicklingError) else f"{type(e).__name__}: {e}"
        sys.exit(f"{refused} is not a readable checkpoint ({reason})")
    args = tyro.cli(Args, default=replace(saved, resume=args.resume, progress_bar=args.progress_bar))
    if args.eval_only:  # watching a policy: as many episodes as asked for
        saved = replace(saved, eval_episodes=args.eval_episodes)
    diff = [f"--{k.replace('_', '-')}: checkpoint {v!r}, now {getattr(args, k)!r}"
            for k, v in asdict(saved).items() if k not in MAY_CHANGE_ON_RESUME and getattr(args, k) != v]
    if diff:
        sys.exit("error: --resume refuses a changed configuration:\n  " + "\n  ".join(diff))
    return args, ckpt


def open_envs(args):
    """The training and evaluation envs, their reward / termination / success functions, the horizon H, and Args
    with the defaults that follow from the env (recorded in args.json; gamma 1 on the mazes: paper, Section V-E)."""
    try:
        env, eval_env = make_env(args), make_env(args, evaluation=True)
        goal_functions = (*curriculum.goal_env_functions(env, args.success_ends_episode), curriculum.off_table(env))
    except (gym.error.Error, ValueError, TypeError) as e:
        sys.exit(f"error: cannot build --env-id {args.env_id!r} with --ise {args.ise}: {e}")
    H = env.spec.max_episode_steps  # the horizon
    if H is None:
        sys.exit(f"error: --env-id {args.env_id!r} has no time limit (max_episode_steps); HiER needs episodes")
    family = curriculum.env_family(env)
    if args.her and args.her_strategy == "final_valid" and goal_functions[3] is None:  # no off-table test
        sys.exit(f"error: --her-strategy final_valid needs a Fetch env (the object off the table, z < "
                 f"{curriculum.FETCH_OFF_TABLE_Z}), not --env-id {args.env_id!r}; on any env: final, future, episode")
    lambda_start, lambda_end = curriculum.PREDEFINED_LAMBDA.get(family, (-float(H), -H / 5.0))  # Eq. 2's ends
    resolved = {"gamma": 1.0 if family == "maze" else 0.95, "hier_lambda_start": lambda_start,
                "hier_lambda_end": lambda_end, "hier_ama_lambda0": -float(H), "hier_ama_lambda_max": -H / 5.0,
                "hier_xi_mode": "prioritized" if args.per else "fix",
                "ise_delta": curriculum.DEFAULT_DELTA.get(args.ise)}
    args = replace(args, **{k: v for k, v in resolved.items() if getattr(args, k) is None})
    return env, eval_env, goal_functions, H, args


def eval_only(args, ckpt, actor, eval_env, success_key, rng, episode):
    """--eval-only: the checkpoint's policy on the evaluation env (c = 1). No lock and no run file: a run training
    in that folder goes on. --capture-video records into the run folder's videos/eval-only-{step}."""
    video_dir = None
    if args.capture_video:
        video_dir = os.path.join(os.path.dirname(os.path.abspath(args.resume)), "videos",
                                 f"eval-only-{ckpt['global_step']}")
        eval_env.close()
        eval_env = make_env(args, evaluation=True, video_dir=video_dir)
    actor.load_state_dict(ckpt["agent"]["actor"])
    success, ret, length = evaluate(actor, eval_env, args.eval_episodes, success_key, rng, episode)
    eval_env.close()  # writes the last video
    print(f"eval-only: {args.resume} (global_step={ckpt['global_step']}), {args.eval_episodes} episodes at c = 1: "
          f"success_rate={success:.6g} mean_return={ret:.6g} mean_length={length:.6g}"
          + (f"\nvideos: {video_dir}" if video_dir else ""))
    return 0


class Run:
    """The run folder, owned by one process (an OS lock, freed when it dies, SIGKILL too), its logs and checkpoints.
    A checkpoint is written at an episode end every --checkpoint-freq steps, on SIGINT / SIGTERM (then it exits) and
    at the end of the run (its last state: --eval-only evaluates it)."""

    def __init__(self, args, ckpt, H):
        self.args, self.ckpt = args, ckpt
        last_step = args.total_timesteps if args.stop_at is None else args.stop_at
        if ckpt and ckpt["global_step"] > last_step:  # refused before the folder is touched
            sys.exit(f"error: --stop-at {args.stop_at} is before the checkpoint's global_step={ckpt['global_step']}")
        finished = os.path.join(os.path.dirname(os.path.abspath(args.resume or ".")), "summary.json")
        if ckpt and ckpt["global_step"] == last_step and os.path.exists(finished):
            sys.exit(f"error: --resume {args.resume!r}: its run finished at global_step={last_step}, nothing to "
                     "train; evaluate it with --eval-only (a run cut by --stop-at goes on with a later --stop-at)")
        name = args.run_name or f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
        self.dir = base = os.path.dirname(os.path.abspath(args.resume)) if ckpt else os.path.join(args.runs_dir, name)
        named = bool(ckpt or args.run_name)
        try:
            for n in itertools.count(2):  # a default name never collides: if its folder exists, the next, __2, __3, ...
                try:
                    os.makedirs(self.dir, exist_ok=named)  # a default name's folder: one process creates it
                    break
                except FileExistsError:
                    if named:
                        raise
                    self.dir = f"{base}__{n}"
            if self.dir != base:
                print(f"the run folder {base!r} exists: this run is {self.dir!r}", flush=True)
            self.ckpt_path = os.path.join(self.dir, "checkpoint.pt")
            self.lock = open(os.path.join(self.dir, "run.lock"), "a+")
            fcntl.flock(self.lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held until this process ends
            if not ckpt and {"args.json", "checkpoint.pt"} & set(os.listdir(self.dir)):
                sys.exit(f"error: the run folder {self.dir!r} (--runs-dir, --run-name) holds a run already: continue "
                         f"it with --resume {self.ckpt_path}, or start a new run with another --run-name")
            self.lock.truncate(0)
            print(os.getpid(), end="", file=self.lock, flush=True)  # the owner's pid, for the message below
            if not ckpt:
                with open(os.path.join(self.dir, "args.json"), "w") as f:
                    json.dump({**asdict(args), "algo": ALGO, "run_name": os.path.basename(self.dir), "horizon": H},
                              f, indent=2)
            self.eval_file = open(os.path.join(self.dir, "eval.csv"), "w", newline="")
        except BlockingIOError:
            holder = re.search(r"\d+", open(self.lock.name).read())
            sys.exit(f"error: the run folder {self.dir!r} is in use by pid {holder.group() if holder else '?'}; "
                     "left untouched")
        except OSError as e:
            sys.exit(f"error: --runs-dir {args.runs_dir!r}: cannot write the run folder {self.dir!r} ({e.strerror})")
        self.video_dir = f"videos/{os.path.basename(self.dir)}" if args.capture_video else None
        if args.track:
            import wandb
            wandb.init(project=args.wandb_project_name, entity=args.wandb_entity, sync_tensorboard=True,
                       config=vars(args), name=os.path.basename(self.dir), save_code=True)
        self.start_step = ckpt["global_step"] + 1 if ckpt else 1
        self.writer = SummaryWriter(self.dir, purge_step=self.start_step if ckpt else None)  # drops later events
        self.writer.add_text("hyperparameters",
                             "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
        self.eval_rows = ckpt["eval_rows"] if ckpt else []  # the eval history; eval.csv is rewritten from it
        self.eval_csv = csv.writer(self.eval_file)
        self.eval_csv.writerows([["global_step", "success_rate", "mean_return", "mean_length"], *self.eval_rows])
        self.eval_file.flush()
        if not ckpt:
            print(f"run folder: {self.dir}", flush=True)
        self.bar = tqdm(total=args.total_timesteps, initial=self.start_step - 1, unit="step",
                        disable=not args.progress_bar)

    def start(self, env, eval_env, rngs, agent, parts, stats):
        """--capture-video's envs; with --resume, the checkpoint's state of the agent, the parts (the components,
        None where unused), the counters and every RNG; the signal handlers. Returns the envs."""
        self.rngs, self.agent, self.stats = rngs, agent, stats
        self.parts = {k: p for k, p in parts.items() if p is not None}
        if self.video_dir:  # fresh envs, the evaluation env recording into videos/{run name}
            env, eval_env = self.fresh_envs(env, eval_env)
        if self.ckpt:
            for k, x in {**agent, **self.parts}.items():  # the parts read their tensors as numpy arrays
                x.load_state_dict(self.ckpt["agent" if k in agent else "parts"][k])
            stats.update(self.ckpt["stats"])
            curriculum.rng_state(env, rngs, self.ckpt["rng"])
            print(f"resumed {self.dir} at global_step={self.ckpt['global_step']}", flush=True)
            if len(self.parts["episode"]):  # the end of a run cut inside an episode (--stop-at): a new one starts
                print(f"the checkpoint ends {len(self.parts['episode'])} steps into an episode: that episode is "
                      "dropped (never stored), the run goes on with a new one", flush=True)
                self.parts["episode"].clear()
        self.last_ckpt_step = self.log_step = self.start_step - 1
        self.start_time = self.log_time = time.time()
        self.stop = []  # the signals received; the run checkpoints at the end of the episode
        signal.signal(signal.SIGINT, self.on_signal)
        signal.signal(signal.SIGTERM, self.on_signal)
        return env, eval_env

    def on_signal(self, signum, frame):
        if self.stop:
            sys.exit(f"second {signal.Signals(signum).name}: exiting without a checkpoint; the last good one stays")
        self.stop.append(signum)
        print(f"{signal.Signals(signum).name}: checkpointing at the end of this episode", flush=True)

    def fresh_envs(self, env, eval_env):
        env.close()
        eval_env.close()
        return make_env(self.args), make_env(self.args, evaluation=True, video_dir=self.video_dir)

    def log_episode(self, global_step, ret, length, success):
        for k, v in (("episodic_return", ret), ("episodic_length", length), ("success_rate", success)):
            self.writer.add_scalar(f"charts/{k}", float(v), global_step)
        self.stats["ep_count"] += 1

    def log_eval(self, global_step, results):  # results: success rate, mean return, mean length
        self.stats["last_eval"] = results[0]
        self.stats["best_eval"] = max(self.stats["best_eval"] or 0.0, results[0])
        self.eval_rows.append([global_step, *results])
        self.eval_csv.writerow(self.eval_rows[-1])
        self.eval_file.flush()
        self.bar.set_postfix_str(f"eval/success_rate={results[0]:.3g}", refresh=False)
        for k, v in zip(("success_rate", "mean_return", "mean_length"), results):
            self.writer.add_scalar(f"eval/{k}", v, global_step)

    def log(self, global_step, scalars):
        """TensorBoard and a progress line on stdout (above the bar), with the steps per second since the last."""
        sps = int((global_step - self.log_step) / max(time.time() - self.log_time, 1e-9))
        self.log_step, self.log_time = global_step, time.time()
        scalars = {"charts/SPS": sps, "charts/threads": torch.get_num_threads(), **scalars}
        for k, v in scalars.items():
            self.writer.add_scalar(k, v, global_step)
        self.bar.write(f"global_step={global_step} episodes={self.stats['ep_count']} "
                       f"eval/success_rate={self.stats['last_eval']} "
                       + " ".join(f"{k}={v:.6g}" for k, v in scalars.items()))
        sys.stdout.flush()

    def end_step(self, global_step, episode_ended, env, eval_env):
        """At an episode end, a checkpoint when one is due (atomic write: a crash keeps the last good one), then
        fresh envs, as a resumed run has (PyBullet keeps state); after a signal, the exit. Returns the envs."""
        self.bar.update()
        due = self.stop or self.args.checkpoint_freq and global_step - self.last_ckpt_step >= self.args.checkpoint_freq
        if not (episode_ended and due):
            return env, eval_env
        self.save(global_step, env)
        if self.stop:
            for f in (self.bar, self.writer, self.eval_file):
                f.close()
            self.free_lock(f"stopped on {signal.Signals(self.stop[0]).name} at global_step={global_step}, checkpointed")
            print(f"stopped at step {global_step}; resume with:\n  python {sys.argv[0]} --resume {self.ckpt_path}")
            sys.exit(128 + self.stop[0])
        state = curriculum.rng_state(env, self.rngs)
        env, eval_env = self.fresh_envs(env, eval_env)
        curriculum.rng_state(env, self.rngs, state)
        return env, eval_env

    def save(self, global_step, env):
        """checkpoint.pt, written to a temporary file and renamed: a crash during the write keeps the last good one."""
        torch.save({"args": {**vars(self.args), "algo": ALGO}, "global_step": global_step, "eval_rows": self.eval_rows,
                    "stats": self.stats, "agent": {k: module.state_dict() for k, module in self.agent.items()},
                    "parts": curriculum.plain({k: part.state_dict() for k, part in self.parts.items()}),
                    "rng": curriculum.plain(curriculum.rng_state(env, self.rngs))}, self.ckpt_path + ".tmp")
        os.replace(self.ckpt_path + ".tmp", self.ckpt_path)
        self.last_ckpt_step = global_step

    def free_lock(self, how):
        """Before the exit: run.lock says that its process ended, and how (the OS frees the lock at the exit)."""
        self.lock.truncate(0)
        print(f"free: pid {os.getpid()} {how}; a script running in this folder holds an OS lock on this file and "
              "writes its pid here", file=self.lock, flush=True)

    def finish(self, last_step, env, eval_env):
        """summary.json (null where no evaluation ran: strict JSON), the checkpoint of the run's last state (unless
        one was written at this step, or --stop-at cut the run and a checkpoint exists: a later --stop-at goes on
        from it bit for bit), --save-model's weights; everything closed; where they are, on stdout."""
        wall = time.time() - self.start_time
        with open(os.path.join(self.dir, "summary.json"), "w") as f:
            json.dump({"global_step": last_step, "best_success_rate": self.stats["best_eval"],
                       "last_success_rate": self.stats["last_eval"], "episodes": self.stats["ep_count"],
                       "wall_time_s": wall, "sps": (last_step - self.start_step + 1) / wall}, f, indent=2)
        kept = last_step < self.args.total_timesteps and os.path.exists(self.ckpt_path)  # cut by --stop-at
        if self.last_ckpt_step != last_step and not kept:  # the last state, for --eval-only
            self.save(last_step, env)
        files = "eval.csv, summary.json, checkpoint.pt"
        if self.args.save_model:
            model = (self.agent["actor"].state_dict(), self.agent["qf"].state_dict())
            torch.save(model, os.path.join(self.dir, f"{self.args.exp_name}.cleanrl_model"))
            files += f", {self.args.exp_name}.cleanrl_model"
        for f in (self.bar, self.eval_file, env, eval_env, self.writer):
            f.close()
        self.free_lock(f"finished this run at global_step={last_step}")
        print(f"finished at global_step={last_step}: {files} and the TensorBoard events are in {self.dir}\n"
              f"evaluate {'the policy of its last checkpoint' if kept else 'its last policy'} with:\n"
              f"  python {sys.argv[0]} --eval-only --resume {self.ckpt_path}",
              flush=True)


if __name__ == "__main__":
    main()
