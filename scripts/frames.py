"""Pick evenly spaced frames of a gait video and save them side by side as one PNG.

    python scripts/frames.py runs/quadruped-seeds/seed0/gait.mp4 docs/figures/quadruped_frames.png

(the README's frame strips were made this way; an MP4 or a GIF, imageio reads either).
"""

from __future__ import annotations

import argparse

import imageio.v2 as imageio
import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video")
    ap.add_argument("out")
    ap.add_argument("--n", type=int, default=4, help="number of frames")
    ap.add_argument("--start", type=float, default=0.2, help="first frame, fraction of the video")
    ap.add_argument("--end", type=float, default=0.5, help="last frame, fraction of the video")
    args = ap.parse_args(argv)
    frames = imageio.mimread(args.video, memtest=False)
    idx = np.linspace(args.start * (len(frames) - 1), args.end * (len(frames) - 1), args.n)
    strip = np.concatenate([np.asarray(frames[int(i)])[..., :3] for i in idx], axis=1)
    imageio.imwrite(args.out, strip)
    print(f"{args.n} of {len(frames)} frames -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
