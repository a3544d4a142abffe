"""Our replay path on the episodes replay_authors.py saved: Episode, her_eligible, her_transitions, ReplayBuffer
(the sac_hier.py defaults: HER final, k = 4, only truncated episodes, min move 0.01); compares the two buffers.

    python -m benchmarks.authors_checks.replay_ours authors.pkl   # from the repository root
"""

import pickle
import sys

import gymnasium as gym
import numpy as np
import panda_gym  # noqa: F401

import buffers
import curriculum

theirs = pickle.load(open(sys.argv[1], "rb"))
compute_reward, compute_terminated, _ = curriculum.goal_env_functions(gym.make("PandaPush-v3"), True)
buf, episode, rng = buffers.ReplayBuffer(200_000, 21, 3), buffers.Episode(50, 18, 3, 3), np.random.default_rng(0)
for steps in theirs["episodes"]:
    episode.clear()
    for s in steps:
        episode.add(s["obs"], s["ag"], s["dg"], s["a"], s["r"], s["obs2"], s["ag2"], s["term"])
    buf.add(*episode.transitions())
    if episode.her_eligible(steps[-1]["trunc"], True, 0.01):
        buf.add(*episode.her_transitions("final", 4, rng, compute_reward, compute_terminated))
n = len(buf)
print(f"rows: ours {n}, authors' {len(theirs['rew'])}")
for key in ("obs", "act", "rew", "next_obs", "term"):
    ours = getattr(buf, key)[:n]
    same = ours.shape == theirs[key].shape and np.array_equal(ours, theirs[key])
    print(f"{key}: {'identical' if same else 'DIFFERENT'}")
