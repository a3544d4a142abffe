# SAC + HiER / HiER+ (highlight experience replay + E2H-ISE curriculum), CleanRL style, one file.
# Paper: Horváth et al., "HiER: Highlight Experience Replay for Boosting Off-Policy Reinforcement
# Learning Agents", IEEE Access 2024. The training loop below is Algorithm 1 (HiER+), line by line.
#   python sac_hier.py --env-id PandaSlide-v3 --hier --ise self-paced      # HiER+ [HER]
import csv
import json
import os
import random
import signal
import sys
import time
from dataclasses import asdict, dataclass
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

import buffers
import curriculum

ALGO = "sac"  # written into args.json and checkpoints


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment (python, numpy, torch, envs, action spaces)"""
    torch_deterministic: bool = True
    """if toggled, `torch.backends.cudnn.deterministic=True`"""
    cuda: bool = False
    """if toggled, train on the GPU when one is available"""
    threads: int = 0
    """torch CPU threads (0: the cores this process may use)"""
    track: bool = False
    """if toggled, this experiment will be tracked with Weights and Biases"""
    wandb_project_name: str = "hier"
    """the wandb's project name"""
    wandb_entity: Optional[str] = None
    """the entity (team) of wandb's project"""
    capture_video: bool = False
    """whether to capture videos of the evaluation episodes (into `videos/{run_name}`; needs moviepy)"""
    save_model: bool = False
    """whether to save the model into `runs/{run_name}`"""
    runs_dir: str = "runs"
    """the folder that holds the run folders"""
    run_name: Optional[str] = None
    """the run folder's name (default: {env_id}__{exp_name}__{seed}__{unix time})"""
    checkpoint_freq: int = 50_000
    """env steps between checkpoints (written at the next episode end; 0: only on SIGINT / SIGTERM)"""
    resume: Optional[str] = None
    """path of a checkpoint.pt to resume from (same configuration; appends to its run folder)"""

    # Algorithm specific arguments
    env_id: str = "PandaSlide-v3"
    """the id of the goal-conditioned environment"""
    success_ends_episode: bool = True
    """end an episode at its first successful step, on every family (Fetch alone never does; authors' runs)"""
    total_timesteps: int = 500_000
    """total env steps of the experiment (T_total)"""
    buffer_size: int = 1_000_000
    """the capacity of the standard replay buffer B_ser"""
    gamma: Optional[float] = None
    """the discount factor gamma (default: 0.95; 1.0 on PointMaze, as in the paper)"""
    tau: float = 0.005
    """target network polyak coefficient"""
    batch_size: int = 256
    """the batch size n of each update (B_ser part + B_hier part)"""
    random_steps: int = 1000
    """env steps of uniform-random actions before the policy acts (authors: start_steps)"""
    learning_starts: int = 100
    """env step from which gradient updates run, while actions may still be random (authors: update_after)"""
    update_every: int = 50
    """env steps between update phases; each phase does `update_every` gradient updates"""
    policy_lr: float = 1e-3
    """the learning rate of the policy network optimizer"""
    q_lr: float = 1e-3
    """the learning rate of the Q network optimizer"""
    hidden_dim: int = 256
    """width of the 3 hidden layers of the actor and each critic"""
    alpha: float = 0.1
    """SAC entropy regularisation coefficient (paper: 0.1, fixed)"""
    autotune: bool = False
    """automatic tuning of the entropy coefficient (target entropy -|A|)"""
    eval_freq: int = 10_000
    """env steps between evaluations (on a separate env with the unchanged mu_0, c = 1)"""
    eval_episodes: int = 100
    """deterministic episodes per evaluation"""
    log_freq: int = 1000
    """env steps between progress prints and SPS / loss logs"""

    # HER: hindsight experience replay (Algorithm 1 line 14)
    her: bool = True
    """add k relabelled (virtual) transitions per real one to B_ser at episode end"""
    her_strategy: Literal["final", "future", "episode"] = "final"
    """HER goal selection strategy"""
    her_k: int = 4
    """virtual transitions per real transition (k)"""
    her_only_truncated: bool = True
    """relabel only episodes that ended by the time limit: a success gets no virtual transitions (authors' runs)"""
    her_min_move: float = 0.01
    """relabel only episodes whose achieved goal moved more than this in x-y (0: every episode; authors' runs)"""

    # PER: prioritized experience replay of B_ser (Algorithm 1 line 28)
    per: bool = False
    """sample B_ser proportionally to |TD| (sum tree)"""
    per_alpha: float = 0.6
    """PER priority exponent alpha"""
    per_beta0: float = 0.4
    """PER importance-sampling exponent beta at t = 0, annealed linearly to 1"""
    per_beta_z_sat: float = 0.8
    """share of total timesteps after which PER beta = 1 (authors' runs)"""
    per_eps: float = 1e-6
    """PER priority offset epsilon"""

    # HiER: highlight experience replay (Section IV-A)
    hier: bool = False
    """store episodes with return R > lambda in a second buffer B_hier and sample from both"""
    hier_buffer_size: int = 1_000_000
    """the capacity of the highlight buffer B_hier"""
    hier_lambda_mode: Literal["fix", "predefined", "ama"] = "predefined"
    """lambda mode: fix, predefined (Eq. 2) or ama (Eq. 3)"""
    hier_lambda_fix: float = -20.0
    """Z_lambda: the constant lambda of the fix mode"""
    hier_lambda_start: Optional[float] = None
    """predefined lambda at t = 0 (default: -H for horizon H; -50 on Panda)"""
    hier_lambda_end: Optional[float] = None
    """predefined lambda after saturation (default: -H/5; -10 on Panda)"""
    hier_lambda_z_sat: float = 0.8
    """z_sat of Eq. 2: share of total timesteps after which lambda saturates"""
    hier_lambda_profile: Literal["linear", "sqrt", "quad"] = "linear"
    """profile of the predefined lambda"""
    hier_ama_lambda0: Optional[float] = None
    """lambda_0 of Eq. 3, used until w returns are seen (default: -H)"""
    hier_ama_lambda_max: Optional[float] = None
    """lambda_max of Eq. 3 (default: -H/5)"""
    hier_ama_m: float = 10.0
    """M of Eq. 3: constant shift over the mean return"""
    hier_ama_w: int = 20
    """w of Eq. 3: window of episode returns"""
    hier_xi_mode: Optional[Literal["fix", "prioritized"]] = None
    """xi mode: fix or prioritized (Eq. 4) (default: prioritized with PER, fix without, as in the paper)"""
    hier_xi: float = 0.5
    """Z_xi: share of the batch sampled from B_hier (fix mode, and the start of prioritized)"""
    hier_xi_alpha: float = 0.95
    """alpha_p of Eq. 4: how much prioritization is used"""
    hier_xi_min: float = 0.1
    """lower clip of the prioritized xi"""
    hier_xi_max: float = 0.9
    """upper clip of the prioritized xi"""
    hier_include_eval: bool = True
    """offer every evaluation episode to B_hier too, with the same lambda test (never to B_ser; authors' runs)"""

    # E2H-ISE: easy-to-hard initial state entropy curriculum (Section IV-B); HiER+ = HiER + ISE
    ise: Literal["none", "predefined", "self-paced", "control", "control-adaptive"] = "none"
    """c schedule that scales the initial state-goal distribution mu_0 (none: c = 1)"""
    ise_z_sat: float = 0.8
    """predefined c: share of total timesteps after which c = 1"""
    ise_profile: Literal["linear", "sqrt", "quad"] = "linear"
    """predefined c: profile"""
    ise_w: int = 20
    """w: window of training successes (self-paced, control)"""
    ise_psi_low: float = 0.2
    """Psi_low of Eq. 5 (self-paced)"""
    ise_psi_high: float = 0.8
    """Psi_high of Eq. 5 (self-paced)"""
    ise_delta: Optional[float] = None
    """delta: step of c (default: 0.05 self-paced, 0.01 control and control-adaptive)"""
    ise_psi: float = 0.8
    """psi of Eq. 6: target training success rate (control)"""
    ise_psi_shift: float = 0.2
    """Delta of Eq. 7: shift over the mean eval success rate (control-adaptive)"""
    ise_psi_max: float = 0.9
    """psi_max of Eq. 7 (control-adaptive)"""
    ise_eval_w: int = 3
    """control-adaptive: number of last eval success rates averaged in Eq. 7"""


def make_env(env_id, seed, success_ends, ise=False, video_dir=None):
    """One goal-conditioned env; E2H-ISE wraps the training env only (evaluation keeps mu_0, c = 1)."""
    env = gym.make(env_id, render_mode="rgb_array") if video_dir else gym.make(env_id)
    if video_dir:
        env = gym.wrappers.RecordVideo(env, video_dir, episode_trigger=lambda e: True, disable_logger=True)
    if success_ends:
        env = curriculum.SuccessEndsEpisode(env)
    if ise:
        env = curriculum.E2HISEWrapper(env)
    env.action_space.seed(seed)
    env.observation_space.seed(seed)
    return env


def flat(o):
    """Network input: concat(observation, desired_goal)."""
    return np.concatenate([o["observation"], o["desired_goal"]]).astype(np.float32)


# Runs that survive: checkpoints hold everything the rest of the run depends on; a resumed run gives the same
# eval.csv as an uninterrupted one. They are written at episode ends, before the reset, so the env's state is
# only its RNGs. These flags may change on resume; any other change is refused.
RESUME_MAY_CHANGE = {"resume", "checkpoint_freq", "runs_dir", "run_name", "threads", "cuda", "track",
                     "wandb_project_name", "wandb_entity", "capture_video", "save_model", "log_freq"}


def save_checkpoint(path, state):
    """Atomic write: a crash during the write keeps the last good checkpoint."""
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


def load_checkpoint(path, args):
    """The checkpoint's state, or an exit naming --resume and what is wrong with it."""
    if not os.path.isfile(path):
        sys.exit(f"error: --resume {path!r}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        saved = ckpt["args"]
    except Exception as e:  # a truncated or foreign file
        sys.exit(f"error: --resume {path!r} is not a readable checkpoint ({type(e).__name__}: {e})")
    if saved.get("algo") != ALGO:
        sys.exit(f"error: --resume {path!r} was written by {saved.get('algo')}_hier.py, not {ALGO}_hier.py")
    current = vars(args)
    diff = [f"--{k.replace('_', '-')}: checkpoint {saved.get(k)!r}, now {current[k]!r}"
            for k in current if k not in RESUME_MAY_CHANGE and saved.get(k) != current[k]]
    if diff:
        sys.exit("error: --resume refuses a changed configuration:\n  " + "\n  ".join(diff))
    return ckpt


def rng_states(env, rngs):
    """Every RNG the rest of the run draws from: python, numpy, torch, ours (replay, HER, resets), the action space."""
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "ours": {k: g.bit_generator.state for k, g in rngs.items()},
            "action_space": env.action_space.np_random.bit_generator.state}


def set_rng_states(s, env, rngs):
    random.setstate(s["python"])
    np.random.set_state(s["numpy"])
    torch.set_rng_state(s["torch"])
    if s["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(s["cuda"])
    for k, g in rngs.items():
        g.bit_generator.state = s["ours"][k]
    env.action_space.np_random.bit_generator.state = s["action_space"]


def validate(args):
    """Bad input: exit with a message that names the flag, before any training starts."""

    def check(ok, msg):
        if not ok:
            sys.exit(f"error: {msg}")

    for flag, value in [("--total-timesteps", args.total_timesteps), ("--batch-size", args.batch_size),
                        ("--buffer-size", args.buffer_size), ("--hier-buffer-size", args.hier_buffer_size),
                        ("--update-every", args.update_every), ("--eval-freq", args.eval_freq),
                        ("--eval-episodes", args.eval_episodes), ("--her-k", args.her_k),
                        ("--hier-ama-w", args.hier_ama_w), ("--ise-w", args.ise_w), ("--ise-eval-w", args.ise_eval_w),
                        ("--hidden-dim", args.hidden_dim), ("--log-freq", args.log_freq)]:
        check(value >= 1, f"{flag} must be >= 1, got {value}")
    check(args.learning_starts >= 0, f"--learning-starts must be >= 0, got {args.learning_starts}")
    check(args.random_steps >= 0, f"--random-steps must be >= 0, got {args.random_steps}")
    check(args.her_min_move >= 0, f"--her-min-move must be >= 0, got {args.her_min_move}")
    check(args.checkpoint_freq >= 0, f"--checkpoint-freq must be >= 0, got {args.checkpoint_freq}")
    check(args.gamma is None or 0.0 <= args.gamma <= 1.0, f"--gamma must be in [0, 1], got {args.gamma}")
    for flag, value in [("--tau", args.tau), ("--hier-xi", args.hier_xi), ("--hier-xi-alpha", args.hier_xi_alpha),
                        ("--hier-xi-min", args.hier_xi_min), ("--hier-xi-max", args.hier_xi_max),
                        ("--hier-lambda-z-sat", args.hier_lambda_z_sat), ("--ise-z-sat", args.ise_z_sat),
                        ("--ise-psi-low", args.ise_psi_low), ("--ise-psi-high", args.ise_psi_high),
                        ("--ise-psi", args.ise_psi), ("--ise-psi-shift", args.ise_psi_shift),
                        ("--ise-psi-max", args.ise_psi_max), ("--per-alpha", args.per_alpha),
                        ("--per-beta0", args.per_beta0), ("--per-beta-z-sat", args.per_beta_z_sat)]:
        check(0.0 <= value <= 1.0, f"{flag} must be in [0, 1], got {value}")
    check(min(args.hier_lambda_z_sat, args.ise_z_sat, args.per_beta_z_sat) > 0,
          "--hier-lambda-z-sat, --ise-z-sat and --per-beta-z-sat must be > 0")
    check(args.ise_delta is None or 0.0 < args.ise_delta <= 1.0, f"--ise-delta must be in (0, 1], got {args.ise_delta}")
    check(args.hier_xi_min <= args.hier_xi_max, "--hier-xi-min must be <= --hier-xi-max")
    check(args.ise_psi_low <= args.ise_psi_high, "--ise-psi-low must be <= --ise-psi-high")
    check(args.per_eps > 0, f"--per-eps must be > 0, got {args.per_eps}")
    check(args.policy_lr > 0 and args.q_lr > 0, "--policy-lr and --q-lr must be > 0")
    check(args.alpha >= 0, f"--alpha must be >= 0, got {args.alpha}")
    if args.capture_video:
        try:
            import moviepy  # noqa: F401
        except ImportError:
            sys.exit("error: --capture-video needs moviepy (pip install moviepy)")
    if args.track:
        try:
            import wandb  # noqa: F401
        except ImportError:
            sys.exit("error: --track needs wandb (pip install wandb)")
    curriculum.register_paper_mazes()
    if args.env_id not in gym.registry:
        sys.exit(f"error: --env-id {args.env_id!r} is not a registered environment "
                 "(e.g. PandaSlide-v3, FetchSlide-v4, PointMaze-S-v3, PointMaze-Wall-v3)")


LOG_STD_MAX = 2
LOG_STD_MIN = -5


class SoftQNetwork(nn.Module):
    """The twin critics Q_1, Q_2 as one batched network: each layer's weights are stacked on a
    leading axis of size 2 and applied with one batched matmul. q(...)[i] is critic i."""

    def __init__(self, obs_dim, act_dim, hidden_dim, n_critics=2):
        super().__init__()
        sizes = [obs_dim + act_dim, hidden_dim, hidden_dim, hidden_dim, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / np.sqrt(fan_in)  # the init of nn.Linear
            self.weights.append(nn.Parameter(torch.empty(n_critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x, a, detach=False):
        """Q values of shape (n_critics, batch). detach=True: no gradient into the critic's weights."""
        h = torch.cat([x, a], -1).unsqueeze(0).expand(len(self.weights[0]), -1, -1)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if detach:
                w, b = w.detach(), b.detach()
            h = torch.baddbmm(b, h, w)
            if i < len(self.weights) - 1:
                h = F.relu(h)
        return h.squeeze(-1)


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy pi(a | s, g)."""

    def __init__(self, obs_dim, act_dim, hidden_dim, action_space):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
        )
        self.fc_mean = nn.Linear(hidden_dim, act_dim)
        self.fc_logstd = nn.Linear(hidden_dim, act_dim)
        high, low = action_space.high, action_space.low
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x):
        h = self.net(x)
        mean = self.fc_mean(h)
        log_std = torch.tanh(self.fc_logstd(h))
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)  # clamp into [MIN, MAX]
        return mean, log_std

    def get_action(self, x):
        """(sampled action, its log-probability, deterministic action)."""
        mean, log_std = self(x)
        std = log_std.exp()
        x_t = mean + std * torch.randn_like(mean)  # reparameterization trick
        y_t = torch.tanh(x_t)
        action = y_t * self.action_scale + self.action_bias
        # log N(x_t; mean, std) minus the log-det of the tanh squashing and scaling
        log_prob = -0.5 * ((x_t - mean) / std).pow(2) - log_std - 0.5 * np.log(2 * np.pi)
        log_prob = log_prob - torch.log(self.action_scale * (1 - y_t.pow(2)) + 1e-6)
        return action, log_prob.sum(-1), torch.tanh(mean) * self.action_scale + self.action_bias

    @torch.no_grad()
    def act(self, x, deterministic=False):
        """The env action for one observation: a sample, or the mean action for evaluation."""
        action, _, mean_action = self.get_action(x.unsqueeze(0))
        return (mean_action if deterministic else action)[0].cpu().numpy()


def reset_seed(rng):
    """A seed for every reset: panda-gym reseeds its task from OS entropy on reset(seed=None)."""
    return int(rng.integers(2**31))


def evaluate(actor, eval_env, n_episodes, success_key, device, rng, b_hier=None, episode=None, global_step=0):
    """Deterministic episodes on the separate c = 1 env (Algorithm 1 lines 32-34).
    Success = the last step of the episode reports success. Given b_hier (authors' protocol), every episode,
    recorded in the spare episode buffer `episode`, is offered to B_hier with the same lambda test."""
    successes, returns, lengths = [], [], []
    for _ in range(n_episodes):
        o, _ = eval_env.reset(seed=reset_seed(rng))
        done, ret, length, info = False, 0.0, 0, {}
        while not done:
            action = actor.act(torch.as_tensor(flat(o), device=device), deterministic=True)
            next_o, r, terminated, truncated, info = eval_env.step(action)
            if b_hier is not None:
                episode.add(o["observation"], o["achieved_goal"], o["desired_goal"], action, r,
                            next_o["observation"], next_o["achieved_goal"], terminated)
            o = next_o
            ret, length, done = ret + float(r), length + 1, terminated or truncated
        if b_hier is not None:
            b_hier.store_episode(episode.transitions(), episode.ret, global_step)  # lambda < R, as in training
            episode.clear()
        successes.append(float(info[success_key]))
        returns.append(ret)
        lengths.append(length)
    return float(np.mean(successes)), float(np.mean(returns)), float(np.mean(lengths))


if __name__ == "__main__":
    args = tyro.cli(Args)
    validate(args)

    # TRY NOT TO MODIFY: envs, resolved defaults, logging
    try:
        env = make_env(args.env_id, args.seed, args.success_ends_episode, ise=args.ise != "none")
    except (gym.error.Error, ValueError, TypeError) as e:
        sys.exit(f"error: cannot build --env-id {args.env_id!r} with --ise {args.ise}: {e}")
    try:
        compute_reward, compute_terminated, success_key = curriculum.goal_env_functions(env, args.success_ends_episode)
    except ValueError as e:
        sys.exit(f"error: {e}")
    H = env.spec.max_episode_steps
    if H is None:
        sys.exit(f"error: --env-id {args.env_id!r} has no time limit (max_episode_steps); HiER needs episodes")
    family = curriculum.env_family(env)
    args.gamma = args.gamma if args.gamma is not None else (1.0 if family == "maze" else 0.95)
    args.hier_lambda_start = args.hier_lambda_start if args.hier_lambda_start is not None else -float(H)
    args.hier_lambda_end = args.hier_lambda_end if args.hier_lambda_end is not None else -H / 5.0
    args.hier_ama_lambda0 = args.hier_ama_lambda0 if args.hier_ama_lambda0 is not None else -float(H)
    args.hier_ama_lambda_max = args.hier_ama_lambda_max if args.hier_ama_lambda_max is not None else -H / 5.0
    args.hier_xi_mode = args.hier_xi_mode or ("prioritized" if args.per else "fix")
    try:
        ise = curriculum.ISECurriculum(
            args.ise, args.total_timesteps, z_sat=args.ise_z_sat, profile=args.ise_profile, psi_low=args.ise_psi_low,
            psi_high=args.ise_psi_high, delta=args.ise_delta, w=args.ise_w, psi=args.ise_psi,
            Delta=args.ise_psi_shift, psi_max=args.ise_psi_max, eval_w=args.ise_eval_w)
    except ValueError as e:
        sys.exit(f"error: {e}")
    args.ise_delta = ise.delta
    ckpt = load_checkpoint(args.resume, args) if args.resume else None
    if ckpt:
        run_dir = os.path.dirname(os.path.abspath(args.resume))
        run_name = os.path.basename(run_dir)
    else:
        run_name = args.run_name or f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
        run_dir = os.path.join(args.runs_dir, run_name)
    ckpt_path = os.path.join(run_dir, "checkpoint.pt")
    video_dir = f"videos/{run_name}" if args.capture_video else None
    eval_env = make_env(args.env_id, args.seed + 1, args.success_ends_episode, video_dir=video_dir)

    os.makedirs(run_dir, exist_ok=True)
    if not ckpt:
        with open(os.path.join(run_dir, "args.json"), "w") as f:
            json.dump({**asdict(args), "algo": ALGO, "run_name": run_name, "horizon": H}, f, indent=2)
    if args.track:
        import wandb

        wandb.init(project=args.wandb_project_name, entity=args.wandb_entity, sync_tensorboard=True,
                   config=vars(args), name=run_name, save_code=True)
    from torch.utils.tensorboard import SummaryWriter

    start_step = ckpt["global_step"] + 1 if ckpt else 1
    writer = SummaryWriter(run_dir, purge_step=start_step if ckpt else None)  # a resumed run drops later events
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
    eval_rows = ckpt["eval_rows"] if ckpt else []  # the eval history; eval.csv is rewritten from it on resume
    eval_file = open(os.path.join(run_dir, "eval.csv"), "w", newline="")
    eval_csv = csv.writer(eval_file)
    eval_csv.writerows([["global_step", "success_rate", "mean_return", "mean_length"], *eval_rows])
    eval_file.flush()

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    torch.set_num_threads(args.threads or len(os.sched_getaffinity(0)))
    torch.set_flush_denormal(True)  # denormal floats slow the ReLU backward on CPU ~10x
    rng = np.random.default_rng(args.seed)  # replay sampling and HER goals
    rngs = {"replay": rng, "reset": np.random.default_rng([args.seed, 1]), "eval": np.random.default_rng([args.seed, 2])}
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    obs_space = env.observation_space
    obs_dim = obs_space["observation"].shape[0] + obs_space["desired_goal"].shape[0]
    goal_dim = obs_space["desired_goal"].shape[0]
    act_dim = env.action_space.shape[0]

    # ALGO LOGIC: initialize agent here (Algorithm 1 lines 1-5)
    actor = Actor(obs_dim, act_dim, args.hidden_dim, env.action_space).to(device)
    qf = SoftQNetwork(obs_dim, act_dim, args.hidden_dim).to(device)
    qf_target = SoftQNetwork(obs_dim, act_dim, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=True)  # one fused kernel per step
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr, fused=True)
    log_alpha = torch.zeros(1, requires_grad=True, device=device)
    a_optimizer = torch.optim.Adam([log_alpha], lr=args.q_lr)
    target_entropy = -float(act_dim)
    agent = {"actor": actor, "qf": qf, "qf_target": qf_target, "q_optimizer": q_optimizer,
             "actor_optimizer": actor_optimizer, "a_optimizer": a_optimizer}
    targets, sources = list(qf_target.parameters()), list(qf.parameters())

    if args.per:  # B_ser
        b_ser = buffers.PrioritizedReplayBuffer(args.buffer_size, obs_dim, act_dim, alpha=args.per_alpha, eps=args.per_eps)
    else:
        b_ser = buffers.ReplayBuffer(args.buffer_size, obs_dim, act_dim)
    b_hier = None  # B_hier
    if args.hier:
        b_hier = buffers.HighlightBuffer(
            args.hier_buffer_size, obs_dim, act_dim, total_timesteps=args.total_timesteps,
            lambda_mode=args.hier_lambda_mode, lambda_fix=args.hier_lambda_fix, lambda_start=args.hier_lambda_start,
            lambda_end=args.hier_lambda_end, lambda_z_sat=args.hier_lambda_z_sat, lambda_profile=args.hier_lambda_profile,
            ama_lambda0=args.hier_ama_lambda0, ama_lambda_max=args.hier_ama_lambda_max, ama_M=args.hier_ama_m,
            ama_w=args.hier_ama_w, xi_mode=args.hier_xi_mode, xi=args.hier_xi, xi_alpha=args.hier_xi_alpha,
            xi_min=args.hier_xi_min, xi_max=args.hier_xi_max)
    episode = buffers.Episode(H, obs_space["observation"].shape[0], goal_dim, act_dim)  # E
    eval_episode = buffers.Episode(H, obs_space["observation"].shape[0], goal_dim, act_dim)  # empty between evals

    def update(data):
        """One SAC update on a mixed batch D = D_ser + D_hier (Algorithm 1 line 27). Returns |TD| per row
        (mean of the twin critics) for PER and the prioritized xi, and the losses."""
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
            alpha_loss = -(log_alpha.exp() * (log_pi.detach() + target_entropy)).mean()
            a_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            a_optimizer.step()

        with torch.no_grad():  # polyak averaging of the target critics
            torch._foreach_lerp_(targets, sources, args.tau)
        return td.detach().abs().mean(0), {"qf_loss": qf_loss.detach(), "actor_loss": actor_loss.detach(),
                                           "qf_values": q.detach().mean(), "alpha": torch.as_tensor(alpha)}

    def to_torch(batch):
        return [torch.as_tensor(x, device=device) for x in (batch.obs, batch.act, batch.rew, batch.next_obs,
                                                            batch.term, batch.weights)]

    # TRY NOT TO MODIFY: resume, signals
    stats = {"ep_count": 0, "n_updates": 0, "best_eval": float("-inf"), "last_eval": float("nan")}
    if ckpt:
        for k, module in agent.items():
            module.load_state_dict(ckpt["agent"][k])
        log_alpha.data.copy_(ckpt["log_alpha"])
        b_ser.load_state_dict(ckpt["b_ser"])
        if b_hier is not None:
            b_hier.load_state_dict(ckpt["b_hier"])
        episode.load_state_dict(ckpt["episode"])
        ise.load_state_dict(ckpt["ise"])
        stats = ckpt["stats"]
        set_rng_states(ckpt["rng"], env, rngs)
        print(f"resumed {run_dir} at global_step={ckpt['global_step']}", flush=True)
    last_ckpt_step = start_step - 1
    stop = []  # the signals received; on the first, the run checkpoints at the end of the current episode

    def on_signal(signum, frame):
        if stop:
            sys.exit(f"second {signal.Signals(signum).name}: exiting without a checkpoint; the last good one stays")
        stop.append(signum)
        print(f"{signal.Signals(signum).name}: checkpointing at the end of this episode", flush=True)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    # TRY NOT TO MODIFY: start the game
    start_time = log_time = time.time()
    log_step, losses, need_reset, beta = start_step - 1, None, True, args.per_beta0
    for global_step in range(start_step, args.total_timesteps + 1):
        if need_reset:  # Algorithm 1 lines 6 and 21: s <- mu_0(c_j)
            if stop or (args.checkpoint_freq and global_step - 1 - last_ckpt_step >= args.checkpoint_freq):
                save_checkpoint(ckpt_path, {
                    "args": {**vars(args), "algo": ALGO}, "global_step": global_step - 1, "eval_rows": eval_rows,
                    "agent": {k: m.state_dict() for k, m in agent.items()}, "log_alpha": log_alpha.detach().clone(),
                    "b_ser": b_ser.state_dict(), "b_hier": b_hier.state_dict() if b_hier is not None else None,
                    "episode": episode.state_dict(), "ise": ise.state_dict(), "stats": stats,
                    "rng": rng_states(env, rngs)})
                last_ckpt_step = global_step - 1
                if not stop:
                    # A resumed run starts from fresh envs; so does this run, so that both go on alike
                    # (PyBullet keeps solver state across resets that no checkpoint can hold).
                    action_rng = env.action_space.np_random.bit_generator.state
                    env.close()
                    eval_env.close()
                    env = make_env(args.env_id, args.seed, args.success_ends_episode, ise=args.ise != "none")
                    eval_env = make_env(args.env_id, args.seed + 1, args.success_ends_episode, video_dir=video_dir)
                    env.action_space.np_random.bit_generator.state = action_rng
                if stop:
                    writer.close()
                    eval_file.close()
                    print(f"stopped at global_step={global_step - 1}; resume with:\n  python {sys.argv[0]} "
                          f"{' '.join(a for a in sys.argv[1:] if a)} --resume {ckpt_path}", flush=True)
                    sys.exit(128 + stop[0])
            if args.ise != "none":
                env.set_c(ise.c)
            o, _ = env.reset(seed=reset_seed(rngs["reset"]))
            need_reset = False

        # ALGO LOGIC: collect data (Algorithm 1 lines 8-11)
        if global_step <= args.random_steps:
            action = env.action_space.sample()
        else:
            action = actor.act(torch.as_tensor(flat(o), device=device))
        next_o, reward, terminated, truncated, info = env.step(action)
        episode.add(o["observation"], o["achieved_goal"], o["desired_goal"], action, reward,
                    next_o["observation"], next_o["achieved_goal"], terminated)
        o = next_o

        if terminated or truncated:  # Algorithm 1 lines 12-22
            real = episode.transitions()
            b_ser.add(*real)  # line 13
            # line 14; authors' protocol: only episodes cut by the time limit, only if the achieved goal moved
            if args.her and episode.her_eligible(truncated, args.her_only_truncated, args.her_min_move):
                b_ser.add(*episode.her_transitions(args.her_strategy, args.her_k, rng, compute_reward, compute_terminated))
            if b_hier is not None:  # lines 15-18: store E in B_hier if lambda_j < R
                b_hier.store_episode(real, episode.ret, global_step)
            success = bool(info[success_key])
            writer.add_scalar("charts/episodic_return", episode.ret, global_step)
            writer.add_scalar("charts/episodic_length", len(episode), global_step)
            writer.add_scalar("charts/success_rate", float(success), global_step)
            ise.update(success, global_step)  # line 19: update c_j (applied at the reset)
            stats["ep_count"] += 1
            episode.clear()  # line 20
            need_reset = True

        # ALGO LOGIC: training (Algorithm 1 lines 23-31)
        if global_step >= args.learning_starts and global_step % args.update_every == 0 and len(b_ser) > 0:
            beta = args.per_beta0 + (1.0 - args.per_beta0) * min(1.0, global_step / (args.per_beta_z_sat * args.total_timesteps))
            finite = torch.ones((), dtype=torch.bool, device=device)
            for _ in range(args.update_every):
                batch, n_ser = buffers.sample_mixed(b_ser, b_hier, args.batch_size, rng, beta)  # lines 24-26
                td_abs, losses = update(to_torch(batch))  # line 27
                stats["n_updates"] += 1
                finite &= torch.isfinite(torch.stack([losses["qf_loss"], losses["actor_loss"], losses["qf_values"]])).all()
                if args.per or (b_hier is not None and b_hier.xi_mode == "prioritized"):
                    td_np = td_abs.cpu().numpy()
                    if args.per:  # line 28: only the B_ser part is re-prioritised
                        b_ser.update_priorities(batch.idx[:n_ser], td_np[:n_ser])
                    if b_hier is not None and n_ser < len(td_np):  # lines 29-30: Eq. 4
                        b_hier.update_xi(float(td_np[:n_ser].mean()) if n_ser else 0.0, float(td_np[n_ser:].mean()))
            if not finite:  # one host sync per update phase
                bad = [k for k in ("qf_loss", "actor_loss", "qf_values") if not torch.isfinite(losses[k])] or ["a loss"]
                sys.exit(f"error: non-finite {', '.join(bad)} at global_step={global_step}; stopping. The last good "
                         f"checkpoint {ckpt_path if os.path.exists(ckpt_path) else '(none yet)'} stays")

        if global_step % args.eval_freq == 0:  # Algorithm 1 lines 32-34
            success_rate, mean_return, mean_length = evaluate(actor, eval_env, args.eval_episodes, success_key, device, rngs["eval"],
                                                              b_hier if args.hier_include_eval else None, eval_episode, global_step)
            stats["last_eval"], stats["best_eval"] = success_rate, max(stats["best_eval"], success_rate)
            ise.record_eval(success_rate)
            eval_rows.append([global_step, success_rate, mean_return, mean_length])
            eval_csv.writerow(eval_rows[-1])
            eval_file.flush()
            writer.add_scalar("eval/success_rate", success_rate, global_step)
            writer.add_scalar("eval/mean_return", mean_return, global_step)
            writer.add_scalar("eval/mean_length", mean_length, global_step)

        if global_step % args.log_freq == 0:
            now = time.time()
            sps = int((global_step - log_step) / max(now - log_time, 1e-9))
            log_step, log_time = global_step, now
            writer.add_scalar("charts/SPS", sps, global_step)
            writer.add_scalar("ise/c", ise.c, global_step)
            if args.per:
                writer.add_scalar("per/beta", beta, global_step)
            if b_hier is not None:
                writer.add_scalar("hier/lambda", b_hier.lam, global_step)
                writer.add_scalar("hier/xi", b_hier.xi, global_step)
                writer.add_scalar("hier/buffer_size", len(b_hier), global_step)
            for k, v in (losses or {}).items():
                writer.add_scalar(f"losses/{k}", v.item(), global_step)
            print(f"global_step={global_step} SPS={sps} episodes={stats['ep_count']} c={ise.c:.2f}"
                  + (f" lambda={b_hier.lam:.1f} xi={b_hier.xi:.2f} |B_hier|={len(b_hier)}" if b_hier is not None else "")
                  + f" eval/success_rate={stats['last_eval']:.2f}", flush=True)

    wall = time.time() - start_time
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump({"global_step": args.total_timesteps, "best_success_rate": stats["best_eval"],
                   "last_success_rate": stats["last_eval"], "episodes": stats["ep_count"],
                   "wall_time_s": wall, "sps": (args.total_timesteps - start_step + 1) / wall}, f, indent=2)
    if args.save_model:
        model_path = os.path.join(run_dir, f"{args.exp_name}.cleanrl_model")
        torch.save((actor.state_dict(), qf.state_dict()), model_path)
        print(f"model saved to {model_path}")
    eval_file.close()
    env.close()
    eval_env.close()
    writer.close()
