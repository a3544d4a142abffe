"""The update of an agent file against the authors' Agent.update (SAC, TD3 or DDPG), from the same weights on the
same batches with the same noise draws, and for TD3 and DDPG the collection noise too.

    python -m benchmarks.authors_checks.update_check <dest>/code authors.pkl [script]

``<dest>/code``: the authors' code (its ``rltrain`` package is imported; it needs only torch, numpy and scipy);
``authors.pkl``: the rows ``replay_authors.py PandaPush authors.pkl`` stored (batches are drawn from them);
``script``: the agent file whose networks and ``update`` run (default: the repository's sac_hier.py; td3_hier.py and
ddpg_hier.py check against the authors' td3 and ddpg agents; the ``update`` closure's source is taken from the file
and run as it is; it imports this repository's buffers.py and curriculum.py). Both start from the authors' initial
weights, copied into ours, and draw their noise (SAC's policy noise, TD3's target smoothing) from one torch
generator state each update. The updates run in phases of 50, as both loops do: the authors' TD3 counts its policy
delay within a phase, ours over the run. The printout is the largest |difference| of the parameters and the losses
after 1, 2, 5, 10, 100 and 500 updates (10 phases), beside the largest |difference| between the authors' agent and a
copy of it whose weights were moved by at most 1e-6 at the start: how far a difference at the level of float
rounding carries two runs of one code apart (Adam's first step is +-lr on every weight, so a gradient near 0 whose
sign the nudge flips moves 2 lr). Then the updates at which each code stepped its actor (TD3's policy delay).
"""

import contextlib
import copy
import importlib
import importlib.util
import os
import pickle
import sys
import textwrap
import types

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
UPDATE_EVERY = 50  # updates per phase, both codes' default
code, rows = sys.argv[1], pickle.load(open(sys.argv[2], "rb"))
script = sys.argv[3] if len(sys.argv) > 3 else os.path.join(ROOT, "sac_hier.py")
algo = os.path.basename(script).split("_")[0]  # sac, td3 or ddpg
sys.path.insert(0, code)  # the authors' code, given on the command line
Agent = importlib.import_module(f"rltrain.agents.{algo}.agent").Agent

spec = importlib.util.spec_from_file_location("agent_script", script)
ours = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ours)
torch.manual_seed(0)
cfg = {"general": {"seed": 0, "init_weights": {"bool": False}}, "environment": {"obs_dim": 21, "act_dim": 3},
       "agent": {"gamma": 0.95, "polyak": 0.995, "learning_rate": 1e-3, "sac": {"alpha": 0.1}, "hidden_sizes":
                 [256, 256, 256], "boundary_min": [-1.0] * 3, "boundary_max": [1.0] * 3,
                 "td3": {"target_noise": 0.2, "noise_clip": 0.5, "policy_delay": 2, "act_noise": 0.1},
                 "ddpg": {"act_noise": 0.1}}}
with contextlib.redirect_stdout(open(os.devnull, "w")):  # their Agent prints its networks
    theirs = Agent(torch.device("cpu"), cfg)


def q_linears(agent):
    """The Linear layers of each of an authors' agent's Q networks (DDPG has one, SAC and TD3 two)."""
    qs = [agent.ac.q] if algo == "ddpg" else [agent.ac.q1, agent.ac.q2]
    return [[m for m in q.q if isinstance(m, torch.nn.Linear)] for q in qs]


linears = q_linears(theirs)
pi = theirs.ac.pi

space = types.SimpleNamespace(high=np.ones(3, np.float32), low=-np.ones(3, np.float32))
if algo == "sac":
    actor, critic = ours.Actor(21, 3, 256, space), ours.SoftQNetwork
    their_actor = {**{k: v for k, v in pi.state_dict().items() if k.startswith("net.")},
                   **{k.replace("mu_layer", "fc_mean").replace("log_std_layer", "fc_logstd"): v
                      for k, v in pi.state_dict().items() if not k.startswith("net.")}}
else:  # their pi.pi: Linear, ReLU, Linear, ReLU, Linear, ReLU, Linear, Tanh
    actor, critic = ours.Actor(21, 3, 256, space, 0.1), ours.QNetwork
    layers = [m for m in pi.pi if isinstance(m, torch.nn.Linear)]
    names = ["net.0", "net.2", "net.4", "fc_mu"]
    their_actor = {f"{n}.{p}": getattr(lin, p) for n, lin in zip(names, layers) for p in ("weight", "bias")}


def copy_their_actor():
    """Their policy's weights as they are now into our actor (the dict holds views of their live parameters)."""
    actor.load_state_dict({**{k: v.detach().clone() for k, v in their_actor.items()},
                           "action_scale": actor.action_scale, "action_bias": actor.action_bias})


copy_their_actor()
qf, qf_target = critic(21, 3, 256, len(linears)), critic(21, 3, 256, len(linears))
with torch.no_grad():
    for i, (w, b) in enumerate(zip(qf.weights, qf.biases)):
        w.copy_(torch.stack([lin[i].weight.T for lin in linears]))
        b.copy_(torch.stack([lin[i].bias[None] for lin in linears]))
qf_target.load_state_dict(qf.state_dict())
qf_target.requires_grad_(False)
actor_target = ours.Actor(21, 3, 256, space, 0.1) if algo != "sac" else None
if actor_target is not None:
    actor_target.load_state_dict(actor.state_dict())
    actor_target.requires_grad_(False)

# the update closure of the script, run on these objects
source = open(script).read()
start = source.index("    def update(data):")
body = textwrap.dedent(source[start:source.index("\n    # ", start)])
targets = ([] if actor_target is None else list(actor_target.parameters())) + list(qf_target.parameters())
sources = ([] if actor_target is None else list(actor.parameters())) + list(qf.parameters())
stats = {"n_updates": 0, "actor_loss": torch.zeros(())}
scope = dict(torch=torch, np=np, actor=actor, actor_target=actor_target, qf=qf, qf_target=qf_target, act_dim=3,
             targets=targets, sources=sources, stats=stats,
             args=types.SimpleNamespace(autotune=False, alpha=0.1, gamma=0.95, tau=0.005, policy_noise=0.2,
                                        noise_clip=0.5, policy_frequency=2),
             q_optimizer=torch.optim.Adam(qf.parameters(), lr=1e-3, fused=True),
             actor_optimizer=torch.optim.Adam(actor.parameters(), lr=1e-3, fused=True),
             log_alpha=torch.nn.Parameter(torch.zeros(1)))
exec(body, scope)


def agent_params(agent):
    """An authors' agent's policy parameters and its Q weights stacked as ours are."""
    lins = q_linears(agent)
    return [p for p in agent.ac.pi.parameters()] + [torch.stack([lin[i].weight.T for lin in lins]) for i in range(4)]


def max_diff(a, b):
    return max(float((x - y).detach().abs().max()) for x, y in zip(a, b))


# the control: the authors' agent against itself with each online weight moved by at most 1e-6, about the float
# difference of the two codes after one update, shows how far rounding alone carries the parameters apart
twin = copy.deepcopy(theirs)
with torch.no_grad():
    g = torch.Generator().manual_seed(1)
    for p in twin.ac.parameters():
        p.add_(torch.rand(p.shape, generator=g) * 2e-6 - 1e-6)


print(f"# {algo}: python -m benchmarks.authors_checks.update_check <dest>/code authors.pkl {os.path.basename(script)}")
rng = np.random.default_rng(0)
their_pi = None
their_steps, our_steps, our_last = [], [], None  # the updates at which each code stepped its actor
for k in range(1, 501):
    idx = rng.integers(0, len(rows["rew"]), 256)
    batch = {key: torch.as_tensor(rows[key][idx]) for key in ("obs", "act", "rew", "next_obs", "term")}
    state = torch.get_rng_state()
    their_q, pi_loss, _ = theirs.update(dict(obs=batch["obs"], act=batch["act"], rew=batch["rew"], obs2=batch[
        "next_obs"], done=batch["term"], weights=torch.ones(256)), (k - 1) % UPDATE_EVERY)  # j of the phase
    their_pi = their_pi if pi_loss is None else pi_loss  # TD3: the last delayed actor loss, as ours reports
    if pi_loss is not None:
        their_steps.append(k)
    torch.set_rng_state(state)
    twin.update(dict(obs=batch["obs"], act=batch["act"], rew=batch["rew"], obs2=batch["next_obs"], done=batch["term"],
                     weights=torch.ones(256)), (k - 1) % UPDATE_EVERY)
    torch.set_rng_state(state)
    _, losses = scope["update"]([*batch.values(), torch.ones(256)])
    stats["n_updates"] += 1
    if losses["actor_loss"] is not our_last:  # TD3 returns the same tensor until its next delayed actor step
        our_steps.append(k)
        our_last = losses["actor_loss"]
    if k in (1, 2, 5, 10, 100, 500):
        mine = [p for p in actor.parameters()] + [w for w in qf.weights]
        dp = max_diff(mine, agent_params(theirs))
        print(f"after {k:3d} updates: max |param diff| {dp:.2e} (authors vs authors moved 1e-6: "
              f"{max_diff(agent_params(twin), agent_params(theirs)):.2e}); qf_loss {float(losses['qf_loss']):.6f} vs "
              f"{their_q:.6f}; actor_loss {float(losses['actor_loss']):.6f} vs {their_pi:.6f}")

print(f"actor steps in {k} updates ({k // UPDATE_EVERY} phases): theirs {len(their_steps)}, ours {len(our_steps)}, "
      f"at the same updates: {their_steps == our_steps}")

if algo != "sac":  # collection noise: theirs mu + act_noise * N(0, 1) from numpy, clipped; ours from torch
    copy_their_actor()  # the same policy on both sides, so that only the noise can differ
    obs = torch.as_tensor(rows["obs"][:2000])
    with torch.no_grad():
        mu = actor(obs)
    torch.manual_seed(1)
    mine = np.stack([ours.Actor.act(actor, {"observation": o[:18].numpy(), "desired_goal": o[18:].numpy()})
                     for o in obs])
    torch.manual_seed(1)
    draws = np.stack([torch.randn(3).numpy() for _ in range(len(obs))])  # the draws ours made, in order
    fed = iter(draws)
    real_randn = np.random.randn
    np.random.randn = lambda n: next(fed)  # their get_action, fed our draws
    theirs_fed = np.stack([theirs.get_action(o.numpy(), False, theirs.act_noise) for o in obs])
    np.random.randn = real_randn
    np.random.seed(1)
    theirs_own = np.stack([theirs.get_action(o.numpy(), False, theirs.act_noise) for o in obs])
    inside = (np.abs(mine) < 1) & (np.abs(theirs_own) < 1)  # unclipped entries: the noise itself
    print(f"collection noise, {len(obs)} observations: max |ours - theirs| with the same N(0, 1) draws "
          f"{np.abs(mine - theirs_fed).max():.2e}; std of (action - mu) where unclipped: ours "
          f"{(mine - mu.numpy())[inside].std():.4f}, theirs with their own draws "
          f"{(theirs_own - mu.numpy())[inside].std():.4f}; clipped entries: ours {(np.abs(mine) == 1).mean():.3f}, "
          f"theirs {(np.abs(theirs_own) == 1).mean():.3f}")
