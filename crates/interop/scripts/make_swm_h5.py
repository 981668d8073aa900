"""A small stable-worldmodel-style HDF5 dataset written by h5py + hdf5plugin (docs/model.md §3.1), the
fixture `fastlewm dataset import-h5` is tested on. Values follow formulas the Rust test
recomputes:

    pixels[r, y, x, c] = (7r + 3y + 5x + 11c) % 256   uint8, Blosc lz4 clevel 5 byte shuffle, chunks of 8 rows
    action[r]          = (r / 2, -r / 4)              float32, NaN on each episode's last row
    episode_idx, step_idx (int32; PushT's name for ep_idx), ep_offset (int64), ep_len (int32)
    proprio[r] = (r, r + 0.5) float32;  state[r] = (0.1r, 0.2r, 0.3r) float64;  reward[r] = 0.01r float32 (1-D)
    goal: (N, 16, 16, 3) uint8, not a state column (import skips it)

Episodes have 7, 5 and 9 steps, frames are 16x16. Usage: python make_swm_h5.py OUT.h5
"""

import sys

import h5py
import hdf5plugin
import numpy as np

LENGTHS = (7, 5, 9)
SIZE = 16


def main():
    out = sys.argv[1]
    n = sum(LENGTHS)
    r, y, x, c = np.meshgrid(np.arange(n), np.arange(SIZE), np.arange(SIZE), np.arange(3), indexing="ij")
    pixels = ((7 * r + 3 * y + 5 * x + 11 * c) % 256).astype(np.uint8)
    rows = np.arange(n, dtype=np.float64)
    action = np.stack([rows / 2, -rows / 4], 1).astype(np.float32)
    ep_offset = np.cumsum((0,) + LENGTHS[:-1]).astype(np.int64)
    ep_len = np.array(LENGTHS, dtype=np.int32)
    action[ep_offset + ep_len - 1] = np.nan
    episode_idx = np.repeat(np.arange(len(LENGTHS)), LENGTHS).astype(np.int32)
    step_idx = np.concatenate([np.arange(length) for length in LENGTHS]).astype(np.int32)
    blosc = hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
    with h5py.File(out, "w") as f:
        f.create_dataset("pixels", data=pixels, chunks=(8, SIZE, SIZE, 3), **blosc)
        f.create_dataset("goal", data=pixels[::-1].copy(), chunks=(8, SIZE, SIZE, 3), **blosc)
        f.create_dataset("action", data=action)
        f.create_dataset("episode_idx", data=episode_idx)
        f.create_dataset("step_idx", data=step_idx)
        f.create_dataset("ep_offset", data=ep_offset)
        f.create_dataset("ep_len", data=ep_len)
        f.create_dataset("proprio", data=np.stack([rows, rows + 0.5], 1).astype(np.float32))
        f.create_dataset("state", data=np.stack([0.1 * rows, 0.2 * rows, 0.3 * rows], 1))
        f.create_dataset("reward", data=(0.01 * rows).astype(np.float32))
    print(f"wrote {out}: {n} rows, {len(LENGTHS)} episodes")


if __name__ == "__main__":
    main()
