"""Datasets written by ``fastlewm collect`` (or imported from stable-worldmodel's HDF5),
from Python: columns as memory-mapped numpy arrays, episodes, LeWM's evaluation pairs and
seeded training clips."""

from __future__ import annotations

import json
import os
from typing import Sequence

import numpy as np

from . import _fastlewm


class Dataset:
    """A dataset directory, validated by the Rust reader on open.

    ``columns`` maps each column name (``pixels``, ``action``, ``ep_idx``, ``step_idx``,
    ``ep_offset``, ``ep_len`` and the env's state columns) to a read-only memory-mapped array:
    nothing is read until it is indexed.
    """

    def __init__(self, path: str | os.PathLike):
        self._core = _fastlewm.Dataset(os.fspath(path))
        #: ``meta.json``: env, image size, action dim, policy, seed, counts, state columns.
        self.meta: dict = json.loads(self._core.meta_json)
        self.columns: dict[str, np.ndarray] = {
            name: np.load(os.fspath(file), mmap_mode="r") for name, file in self._core.column_files
        }

    @property
    def path(self) -> str:
        return os.fspath(self._core.dir)

    @property
    def env(self) -> str:
        return self.meta["env"]

    def __len__(self) -> int:
        """Rows (frames)."""
        return len(self._core)

    def __repr__(self) -> str:
        return f"Dataset({self.path!r}, env={self.env}, {self.episodes} episodes, {len(self)} rows, {self.image_size} px)"

    @property
    def episodes(self) -> int:
        return self._core.episodes

    @property
    def image_size(self) -> int:
        return self._core.image_size

    @property
    def action_dim(self) -> int:
        return self._core.action_dim

    @property
    def action_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, std)`` of the actions over rows without NaN: LeWM's normaliser."""
        return self._core.action_stats

    def episode(self, e: int) -> dict[str, np.ndarray]:
        """Every column's rows of episode ``e`` (views of the memory maps)."""
        start, stop = self._core.episode_rows(e)
        return {name: col[start:stop] for name, col in self.columns.items() if name not in ("ep_offset", "ep_len")}

    def state(self, row: int) -> np.ndarray:
        """The flat env state of ``row`` (what ``Env.set_state`` takes)."""
        return self._core.state(row)

    def eval_pairs(self, n: int = 50, seed: int = 42) -> list[tuple[int, int]]:
        """LeWM's protocol: ``n`` (start row, goal row) pairs, the goal 25 steps later."""
        return self._core.eval_pairs(n, seed)

    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple[list[int], list[int]]:
        """The episode-level (train, validation) split ``fastlewm train`` makes."""
        return self._core.split(val_fraction, seed)

    # -- stable-worldmodel's dataset protocol (World.evaluate(dataset=...)) ----------------
    @property
    def column_names(self) -> list[str]:
        """The per-row columns, as stable-worldmodel's datasets name them."""
        return [n for n in self.columns if n not in ("ep_offset", "ep_len")]

    def load_chunk(self, episodes: Sequence[int], starts: Sequence[int], ends: Sequence[int]) -> list[dict]:
        """Rows ``starts[i]:ends[i]`` (steps within episode ``episodes[i]``) of every column,
        as stable-worldmodel's ``load_chunk`` gives them: torch tensors, pixels channels-first
        ``(T, 3, S, S)``. This lets ``World.evaluate(dataset=ds, ...)`` draw its starts and
        goals from our datasets."""
        import torch

        out = []
        for e, a, b in zip(episodes, starts, ends):
            start, stop = self._core.episode_rows(int(e))
            if not (0 <= int(a) < int(b) <= stop - start):
                raise ValueError(f"steps {a}:{b} of episode {e}, which has {stop - start} rows")
            rows = slice(start + int(a), start + int(b))
            chunk = {n: torch.from_numpy(np.array(self.columns[n][rows])) for n in self.column_names}
            chunk["pixels"] = chunk["pixels"].permute(0, 3, 1, 2)
            out.append(chunk)
        return out

    def clips(
        self, num_steps: int, batch_size: int, *, seed: int = 0, frameskip: int = 5, episodes: Sequence[int] | None = None
    ) -> "_fastlewm.Clips":
        """A sampler of training clips: ``clips.batch(step)`` gives frames ``[B, T, S, S, 3]``
        and z-scored action blocks ``[B, T, frameskip * A]``, a pure function of seed and step."""
        return self._core.clips(num_steps, batch_size, seed=seed, frameskip=frameskip, episodes=None if episodes is None else list(episodes))
