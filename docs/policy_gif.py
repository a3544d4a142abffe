"""The README's GIF: a few evaluation episodes of a trained policy, recorded by the agent script itself
(`--resume <checkpoint.pt> --eval-only --capture-video`, deterministic actions at c = 1) and joined into one GIF.

    pip install 'moviepy>=2'
    python docs/policy_gif.py <run folder>/checkpoint.pt --episodes 3 --out docs/figures/policy.gif

A checkpoint of the older format (commit 59e5a4a and earlier: numpy arrays inside, e.g. the Table 3 grid's) is
converted first into a scratch folder: it is read with `torch.load(weights_only=True)` and only numpy's array
types allow-listed, so nothing in it runs either; the videos then go to that scratch folder, not the run's.
"""

import argparse
import glob
import os
import subprocess
import sys
import tempfile

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NUMPY_TYPES = [np.dtype, np.ndarray, np._core.multiarray._reconstruct, bytes,  # what an array's pickle names
               *(getattr(np.dtypes, name) for name in np.dtypes.__all__)]
PARTS = ("b_ser", "b_hier", "episode", "ise")  # the old format kept these beside the networks in ckpt["parts"]


def load(path):
    """The checkpoint, read with weights_only=True: tensors, plain data and (older format) numpy arrays only."""
    with torch.serialization.safe_globals(NUMPY_TYPES):
        return torch.load(path, map_location="cpu", weights_only=True)


def convert(ckpt, out_path):
    """Write `ckpt` (older format) in today's: the networks under "agent", the numpy state of the buffers and RNGs
    as tensors. B_hier's offered / admitted counters did not exist then: they start at 0."""
    sys.path.insert(0, ROOT)
    import curriculum  # the agents' own numpy -> tensor (plain)

    parts = ckpt["parts"]
    if "b_hier" in parts:
        parts["b_hier"].update(offered=0, admitted=0)
    ckpt["args"].update(eval_only=False, progress_bar=False)
    ckpt["agent"] = {k: v for k, v in parts.items() if k not in PARTS}
    ckpt["parts"] = curriculum.plain({k: v for k, v in parts.items() if k in PARTS})
    ckpt["rng"] = curriculum.plain(ckpt["rng"])
    torch.save(ckpt, out_path)
    return ckpt["args"]["algo"]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="a run's checkpoint.pt")
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes in the GIF")
    parser.add_argument("--out", default="docs/figures/policy.gif", help="the GIF to write")
    parser.add_argument("--width", type=int, default=320, help="width of the GIF in pixels")
    parser.add_argument("--fps", type=int, default=12, help="frames per second of the GIF")
    args = parser.parse_args()
    try:  # moviepy 2: its top-level names (1.x has them in moviepy.editor)
        from moviepy import VideoFileClip, concatenate_videoclips
    except ImportError:
        sys.exit("error: docs/policy_gif.py needs moviepy 2 (pip install 'moviepy>=2')")

    with tempfile.TemporaryDirectory() as scratch:
        ckpt = args.checkpoint
        saved = load(ckpt)
        algo = saved["args"]["algo"]
        if "agent" not in saved:  # the older format
            ckpt = os.path.join(scratch, "checkpoint.pt")
            convert(saved, ckpt)
            print(f"{args.checkpoint}: older format, converted to {ckpt}")
        del saved
        cmd = [sys.executable, os.path.join(ROOT, f"{algo}_hier.py"), "--resume", ckpt, "--eval-only",
               "--eval-episodes", str(args.episodes), "--capture-video", "--threads", "1", "--no-progress-bar"]
        print(" ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True)
        videos = sorted(glob.glob(os.path.join(os.path.dirname(ckpt), "videos", "eval-only-*", "*.mp4")),
                        key=os.path.getmtime)[-args.episodes:]  # this command's episodes, in their order
        clips = [VideoFileClip(v) for v in videos]
        gif = concatenate_videoclips(clips).resized(width=args.width)
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        gif.write_gif(args.out, fps=args.fps, logger=None)
        for clip in clips:
            clip.close()
    print(f"{args.out}: {len(videos)} episodes, {os.path.getsize(args.out) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
