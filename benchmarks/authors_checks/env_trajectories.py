"""Fixed-action trajectories of PandaPush-v3 and PandaSlide-v3, saved to compare two installs bit for bit.

    python -m benchmarks.authors_checks.env_trajectories ours.npz   # from the repository root
    <authors' venv>/bin/python -m benchmarks.authors_checks.env_trajectories authors.npz
    python -m benchmarks.authors_checks.env_trajectories --compare ours.npz authors.npz
"""

import sys

import numpy as np

if sys.argv[1] == "--compare":
    a, b = np.load(sys.argv[2]), np.load(sys.argv[3])
    diff = [float(np.abs(a[k] - b[k]).max()) for k in a.files]
    print(f"{len(diff)} trajectories, max |difference| {max(diff)}")
    sys.exit(0)

import gymnasium as gym  # noqa: E402
import panda_gym  # noqa: E402, F401

out = {}
for env_id in ("PandaPush-v3", "PandaSlide-v3"):
    env = gym.make(env_id)
    for seed in range(5):
        o, _ = env.reset(seed=seed)
        rng, rows = np.random.default_rng(100 + seed), [np.r_[o["observation"], o["desired_goal"], 0, 0, 0]]
        for _ in range(50):
            o, r, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            rows.append(np.r_[o["observation"], o["desired_goal"], r, terminated, truncated])
            if terminated or truncated:
                break
        out[f"{env_id}_{seed}"] = np.array(rows, np.float64)
np.savez(sys.argv[1], **out)
print(gym.__version__, np.__version__, {k: len(v) for k, v in out.items()})
