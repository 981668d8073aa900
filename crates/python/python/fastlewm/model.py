"""World models from Python: a run trained by ``fastlewm train`` or imported from LeWM or the
released Fast-LeWM, on the fused CPU engine (default) or burn.

``WorldModel.get_cost`` follows stable-worldmodel's ``Costable`` protocol, so SWM's own
solvers can drive our model; ``fastlewm.CEMSolver`` runs the whole CEM loop in Rust instead.
"""

from __future__ import annotations

import json
import os
from typing import Any, Sequence

import numpy as np

from . import _fastlewm
from ._arrays import as_array, current_frames, frames_uint8, is_torch, like


class WorldModel:
    """A JEPA world model: encoder, projector and LeWM's or Fast-LeWM's dynamics.

    Load one with :meth:`WorldModel.load`. Latents are float32 ``[.., D]``; action blocks are
    z-scored with the run's action statistics, ``frameskip * action_dim`` values each (the
    planner's layout, and stable-worldmodel's with ``action_block = frameskip``).
    """

    def __init__(self, core: _fastlewm.Model, beta: float = 0.0, consistency_blocks: Sequence[int] | None = None):
        self._core = core
        #: Self-consistency weight of :meth:`get_cost` and the solvers (0: terminal cost only).
        self.beta = float(beta)
        #: Blocks per self-consistency hop (default the release's ``[2, H - 2]``).
        self.consistency_blocks = list(consistency_blocks) if consistency_blocks is not None else None

    @classmethod
    def load(
        cls,
        run_dir: str | os.PathLike,
        *,
        engine: str | None = None,
        precision: str = "fp32",
        device: str = "cpu",
        beta: float = 0.0,
        consistency_blocks: Sequence[int] | None = None,
    ) -> "WorldModel":
        """Loads ``RUN/config.json`` and ``RUN/model.safetensors``.

        engine: ``"fused"`` (the fused CPU engine, the default on the CPU) or ``"burn"``
        (burn's forward; the only engine on a GPU). precision: ``"fp32"``, or ``"bf16"`` on a
        CPU with AMX (fused engine). device: ``"cpu"``, ``"wgpu"``, ``"wgpu:N"`` or ``"auto"``
        (GPU devices need a wheel built with the ``wgpu`` feature, docs/python.md).
        Raises FileNotFoundError for a missing run directory, ValueError for a setting that
        does not exist, FastlewmError for a damaged or mismatched checkpoint.
        """
        core = _fastlewm.Model.load(os.fspath(run_dir), engine, precision, device)
        return cls(core, beta=beta, consistency_blocks=consistency_blocks)

    # -- what the model is ---------------------------------------------------------------
    @property
    def names(self) -> tuple[str, str]:
        """``(model, variant)``, e.g. ``("fast-lewm", "full")``."""
        return self._core.names

    @property
    def env(self) -> str:
        """The environment the run was trained on (``two-room``, ``pusht``, ...)."""
        return self._core.env

    @property
    def image_size(self) -> int:
        return self._core.image_size

    @property
    def latent_dim(self) -> int:
        return self._core.latent_dim

    @property
    def action_dim(self) -> int:
        """Values of one primitive env action."""
        return self._core.action_dim

    @property
    def block_dim(self) -> int:
        """Values of one action block (``frameskip * action_dim``)."""
        return self._core.block_dim

    @property
    def frameskip(self) -> int:
        return self._core.block_dim // self._core.action_dim

    @property
    def engine(self) -> str:
        """The engine's report name: ``fastlewm``, ``fastlewm-bf16`` or ``burn``."""
        return self._core.engine

    @property
    def device(self) -> str:
        return self._core.device

    @property
    def run_dir(self) -> str:
        return os.fspath(self._core.run_dir)

    @property
    def config(self) -> dict:
        """The run's ``config.json``."""
        return json.loads(self._core.config_json)

    @property
    def action_mean(self) -> np.ndarray:
        return self._core.action_mean

    @property
    def action_std(self) -> np.ndarray:
        return self._core.action_std

    def __repr__(self) -> str:
        model, variant = self.names
        return (
            f"WorldModel({model}/{variant}, env={self.env}, {self.image_size} px, D={self.latent_dim}, "
            f"engine={self.engine}, device={self.device!r})"
        )

    # -- the model's functions -----------------------------------------------------------
    def encode(self, pixels: Any) -> Any:
        """Latents ``[N, D]`` of frames: uint8 ``[N, S, S, 3]`` (or one ``[S, S, 3]``), or
        stable-worldmodel's ImageNet-normalised float ``[N, 3, S, S]``. Returns a torch tensor
        when given one, else a numpy array."""
        frames = frames_uint8(pixels, self.image_size)
        return like(self._core.encode(frames), is_torch(pixels))

    def predict(self, z: Any, action_blocks: Any) -> Any:
        """Every predicted latent ``[B, n, D]`` of z-scored action blocks ``[B, n, block_dim]``
        (or ``[n, block_dim]`` for one sequence) from ``z``: ``[D]`` or ``[1, D]`` (shared by
        all sequences) or ``[B, D]``."""
        blocks = as_array(action_blocks, np.float32, "action_blocks")
        if blocks.ndim == 2:
            blocks = blocks[None]
        out = self._core.predict(as_array(z, np.float32, "z"), blocks)
        return like(out, is_torch(z) or is_torch(action_blocks))

    def costs(self, z0: Any, goal: Any, candidates: Any) -> np.ndarray:
        """The planner's cost of each candidate ``[S, H, block_dim]`` from latent ``z0`` toward
        the goal latent ``goal`` (both ``[D]``): ``||z_H - goal||^2``, plus ``beta`` times the
        self-consistency term: the function ``fastlewm eval``'s CEM minimises."""
        return self._core.costs(
            as_array(z0, np.float32, "z0").reshape(-1),
            as_array(goal, np.float32, "goal").reshape(-1),
            as_array(candidates, np.float32, "candidates"),
            self.beta,
            self.consistency_blocks,
        )

    def plan(self, z0: Any, goal: Any, **cem: Any) -> dict:
        """LeWM's CEM toward ``goal`` from ``z0``, in Rust. Settings (keywords): ``samples``
        (300), ``iterations`` (30), ``elites`` (30), ``horizon`` (5), ``init_std`` (1.0),
        ``seed`` (0), ``init_mean`` (``[H, block_dim]``, default zeros). Returns ``plan``
        (``[H, block_dim]`` z-scored), ``best_cost`` per iteration, ``last_candidates`` and
        ``last_costs`` of the final iteration, ``dynamics_s`` and ``total_s``."""
        if "init_mean" in cem and cem["init_mean"] is not None:
            cem["init_mean"] = as_array(cem["init_mean"], np.float32, "init_mean")
        return self._core.plan(
            as_array(z0, np.float32, "z0").reshape(-1),
            as_array(goal, np.float32, "goal").reshape(-1),
            beta=self.beta,
            hops=self.consistency_blocks,
            **cem,
        )

    def to_env_actions(self, blocks: Any) -> np.ndarray:
        """Z-scored action blocks ``[..., H, block_dim]`` as primitive env actions
        ``[..., H * frameskip, action_dim]`` in env units (the run's statistics)."""
        b = as_array(blocks, np.float32, "blocks")
        if b.ndim < 2 or b.shape[-1] != self.block_dim:
            raise ValueError(f"blocks of shape {b.shape}: expected [..., H, {self.block_dim}]")
        a = b.reshape(*b.shape[:-2], b.shape[-2] * self.frameskip, self.action_dim)
        return a * self.action_std + self.action_mean

    def action_scaler(self) -> "ActionScaler":
        """The run's action normaliser with stable-worldmodel's ``Transformable`` methods, for
        ``WorldModelPolicy(process={"action": model.action_scaler()})``."""
        return ActionScaler(self.action_mean, self.action_std)

    # -- stable-worldmodel's Costable protocol -------------------------------------------
    def get_cost(self, info_dict: dict, action_candidates: Any) -> Any:
        """Costs ``(B, S)`` of action candidates ``(B, S, H, block_dim)`` (z-scored), with
        stable-worldmodel's ``Costable`` semantics: ``info_dict["pixels"]`` holds the current
        frames and ``info_dict["goal"]`` the goal frames, as SWM's solvers pass them
        (``(B, S, T, ...)`` after their expansion, or ``(B, T, ...)`` / ``(B, ...)``; the last
        of ``T`` history frames is used). The latents are cached in ``info_dict`` as ``emb``
        and ``goal_emb`` (``(B, D)``), so the solver's later iterations reuse them; given
        ones are used as they are. Returns a torch tensor when the candidates are one."""
        cands = as_array(action_candidates, np.float32, "action_candidates")
        if cands.ndim != 4 or cands.shape[-1] != self.block_dim:
            raise ValueError(
                f"action_candidates of shape {cands.shape}: expected (batch, samples, horizon, {self.block_dim})"
            )
        b = cands.shape[0]
        z = self._latents(info_dict, "emb", "pixels", b)
        g = self._latents(info_dict, "goal_emb", "goal", b)
        out = np.stack([self.costs(z[i], g[i], cands[i]) for i in range(b)])
        return like(out, is_torch(action_candidates))

    def _latents(self, info: dict, key: str, pixels_key: str, batch: int) -> np.ndarray:
        """``(batch, D)`` latents from ``info[key]`` or, encoded once and cached there, from the
        last frame of ``info[pixels_key]``."""
        if key in info:
            e = as_array(info[key], np.float32, key)
            while e.ndim > 2:  # (B, S, T, D) or (B, T, D): the first sample, the last frame.
                e = e[:, 0] if e.ndim == 4 else e[:, -1]
        else:
            if pixels_key not in info:
                raise KeyError(f"info_dict has neither '{key}' nor '{pixels_key}' (the frames to encode)")
            e = self.encode(current_frames(info[pixels_key]))
            info[key] = e
        if e.shape != (batch, self.latent_dim):
            raise ValueError(f"info_dict['{key}'] has shape {e.shape}: expected ({batch}, {self.latent_dim})")
        return e


class ActionScaler:
    """Z-scoring of primitive actions with fixed statistics: ``transform`` and
    ``inverse_transform`` as sklearn's ``StandardScaler`` (stable-worldmodel's action process)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray):
        self.mean = np.asarray(mean, np.float32)
        self.std = np.asarray(std, np.float32)

    def transform(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, np.float32) - self.mean) / self.std).astype(np.float32)

    def inverse_transform(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float32) * self.std + self.mean).astype(np.float32)
