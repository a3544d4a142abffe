"""The SAC update of a script against the authors' Agent.update, from the same weights on the same batches.

    python -m benchmarks.authors_checks.update_check <dest>/code authors.pkl [script]

``<dest>/code``: the authors' code (its ``rltrain`` package is imported; it needs only torch, numpy and scipy);
``authors.pkl``: the rows replay_authors.py stored (batches are drawn from them); ``script``: the agent file whose
Actor, SoftQNetwork and ``update`` run (default: the repository's sac_hier.py; the ``update`` closure's source is
taken from the file and run as it is; it imports this repository's buffers.py and curriculum.py). Both start from
the authors' initial weights, copied into ours, and draw the policy noise from one torch generator state each
update; the printout is the largest |difference| of the parameters and the losses after 1, 2, 5, 10, 100 and 500
updates.
"""

import importlib.util
import os
import pickle
import sys
import textwrap
import types

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
code, rows = sys.argv[1], pickle.load(open(sys.argv[2], "rb"))
script = sys.argv[3] if len(sys.argv) > 3 else os.path.join(ROOT, "sac_hier.py")
sys.path.insert(0, code)  # the authors' code, given on the command line
from rltrain.agents.sac.agent import Agent  # noqa: E402

spec = importlib.util.spec_from_file_location("agent_script", script)
ours = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ours)
torch.manual_seed(0)
cfg = {"general": {"seed": 0, "init_weights": {"bool": False}}, "environment": {"obs_dim": 21, "act_dim": 3},
       "agent": {"gamma": 0.95, "polyak": 0.995, "learning_rate": 1e-3, "sac": {"alpha": 0.1}, "hidden_sizes":
                 [256, 256, 256], "boundary_min": [-1.0] * 3, "boundary_max": [1.0] * 3}}
theirs = Agent(torch.device("cpu"), cfg)

space = types.SimpleNamespace(high=np.ones(3, np.float32), low=-np.ones(3, np.float32))
actor, qf, qf_target = ours.Actor(21, 3, 256, space), ours.SoftQNetwork(21, 3, 256), ours.SoftQNetwork(21, 3, 256)
pi = theirs.ac.pi
actor.load_state_dict({**{k: v for k, v in pi.state_dict().items() if k.startswith("net.")},
                       **{k.replace("mu_layer", "fc_mean").replace("log_std_layer", "fc_logstd"): v
                          for k, v in pi.state_dict().items() if not k.startswith("net.")},
                       "action_scale": actor.action_scale, "action_bias": actor.action_bias})
with torch.no_grad():
    linears = [[m for m in q.q if isinstance(m, torch.nn.Linear)] for q in (theirs.ac.q1, theirs.ac.q2)]
    for i, (w, b) in enumerate(zip(qf.weights, qf.biases)):
        w.copy_(torch.stack([lin[i].weight.T for lin in linears]))
        b.copy_(torch.stack([lin[i].bias[None] for lin in linears]))
qf_target.load_state_dict(qf.state_dict())
qf_target.requires_grad_(False)

# the update closure of the script, run on these objects
source = open(script).read()
start = source.index("    def update(data):")
body = textwrap.dedent(source[start:source.index("\n    # ", start)])
scope = dict(torch=torch, np=np, actor=actor, qf=qf, qf_target=qf_target, act_dim=3,
             targets=list(qf_target.parameters()), sources=list(qf.parameters()),
             args=types.SimpleNamespace(autotune=False, alpha=0.1, gamma=0.95, tau=0.005),
             q_optimizer=torch.optim.Adam(qf.parameters(), lr=1e-3, fused=True),
             actor_optimizer=torch.optim.Adam(actor.parameters(), lr=1e-3, fused=True),
             log_alpha=torch.nn.Parameter(torch.zeros(1)))
exec(body, scope)


def their_params():
    q = [torch.stack([lin[i].weight.T for lin in linears]) for i in range(4)]
    return [p for p in pi.parameters()] + q


rng = np.random.default_rng(0)
for k in range(1, 501):
    idx = rng.integers(0, len(rows["rew"]), 256)
    batch = {key: torch.as_tensor(rows[key][idx]) for key in ("obs", "act", "rew", "next_obs", "term")}
    state = torch.get_rng_state()
    their_q, their_pi, _ = theirs.update(dict(obs=batch["obs"], act=batch["act"], rew=batch["rew"], obs2=batch[
        "next_obs"], done=batch["term"], weights=torch.ones(256)), 0)
    torch.set_rng_state(state)
    _, losses = scope["update"]([*batch.values(), torch.ones(256)])
    if k in (1, 2, 5, 10, 100, 500):
        mine = [p for p in actor.parameters()] + [w for w in qf.weights]
        dp = max(float((a - b).abs().max()) for a, b in zip(mine, their_params()))
        print(f"after {k:3d} updates: max |param diff| {dp:.2e}; qf_loss {float(losses['qf_loss']):.6f} vs "
              f"{their_q:.6f}; actor_loss {float(losses['actor_loss']):.6f} vs {their_pi:.6f}")
