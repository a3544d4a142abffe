"""The authors' replay path on 60 scripted PandaPush-v3 episodes: their GymPanda, HER and ReplayBuffer, stored as
their runner does (real transitions, then HER if the episode was truncated). Run in their venv, from their code:

    cd <dest>/code && PYTHONPATH=. <dest>/venv/bin/python <repo>/benchmarks/authors_checks/replay_authors.py \
        <config.yaml> authors.pkl
"""

import pickle
import sys

import numpy as np
import yaml
from rltrain.algos.her.HER import HER
from rltrain.buffers.replay import ReplayBuffer
from rltrain.taskenvs.GymPanda import GymPanda

cfg, fw = yaml.safe_load(open(sys.argv[1])), yaml.safe_load(open("cfg_framework/config_framework.yaml"))
fw.update(yaml.safe_load(open("cfg_framework/config_tasks.yaml")))
task = GymPanda(cfg, fw)
buf = ReplayBuffer(21, 3, 200_000)
her = HER(cfg, fw, task, buf)
episodes = []
for seed in range(60):
    od, _ = task.env.reset(seed=seed)
    o = np.concatenate((od["observation"], od["desired_goal"]))
    rng, ep, raw = np.random.default_rng(1000 + seed), [], []
    while True:  # push from behind the object towards the goal, with noise growing with the seed
        ee, obj, goal = o[0:3], o[6:9], o[18:21]
        behind = obj + 0.05 * (obj - goal) / (np.linalg.norm(obj - goal) + 1e-9)
        target = behind if np.linalg.norm(ee[:2] - behind[:2]) > 0.02 and len(ep) < 25 else goal
        a = np.clip(10 * (target - ee) + rng.normal(0, 0.3 + 0.02 * seed, 3), -1, 1).astype(np.float32)
        o2d, r, terminated, truncated, _ = task.env.step(a)
        o2 = np.concatenate((o2d["observation"], o2d["desired_goal"]))
        ep.append((o, a, float(r), o2, False if len(ep) + 1 == 50 else terminated or truncated))
        raw.append(dict(obs=od["observation"], ag=od["achieved_goal"], dg=od["desired_goal"], a=a, r=float(r),
                        obs2=o2d["observation"], ag2=o2d["achieved_goal"], term=terminated, trunc=truncated))
        o, od = o2, o2d
        if terminated or truncated:
            break
    for transition in ep:
        buf.store(*transition)
    if truncated:
        her.add_virtial_experience(ep)
    episodes.append(raw)
n = buf.size
pickle.dump(dict(episodes=episodes, obs=buf.obs_buf[:n], act=buf.act_buf[:n], rew=buf.rew_buf[:n],
                 next_obs=buf.obs2_buf[:n], term=buf.done_buf[:n]), open(sys.argv[2], "wb"))
print(f"{len(episodes)} episodes, {sum(e[-1]['term'] for e in episodes)} successes, {n} rows")
