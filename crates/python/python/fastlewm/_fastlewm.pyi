"""Type stubs of the Rust extension module (crates/python/src). Use the Python classes of
``fastlewm`` (WorldModel, CEMSolver, FastlewmEnv, Dataset); these are their core."""

from os import PathLike
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

class FastlewmError(RuntimeError): ...

def kernels() -> str: ...
def env_names() -> list[str]: ...

class Model:
    @staticmethod
    def load(run_dir: str | PathLike, engine: str | None = None, precision: str = "fp32", device: str = "cpu") -> Model: ...
    def encode(self, frames: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]: ...
    def predict(self, z: npt.NDArray[np.float32], blocks: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...
    def costs(
        self,
        z0: npt.NDArray[np.float32],
        goal: npt.NDArray[np.float32],
        candidates: npt.NDArray[np.float32],
        beta: float = 0.0,
        hops: Sequence[int] | None = None,
    ) -> npt.NDArray[np.float32]: ...
    def plan(
        self,
        z0: npt.NDArray[np.float32],
        goal: npt.NDArray[np.float32],
        *,
        samples: int = 300,
        iterations: int = 30,
        elites: int = 30,
        horizon: int = 5,
        init_std: float = 1.0,
        seed: int = 0,
        beta: float = 0.0,
        hops: Sequence[int] | None = None,
        init_mean: npt.NDArray[np.float32] | None = None,
    ) -> dict[str, Any]: ...
    def optimise(
        self,
        planner: str,
        settings: str | None,
        z0: npt.NDArray[np.float32],
        goal: npt.NDArray[np.float32],
        *,
        seed: int = 0,
        beta: float = 0.0,
        hops: Sequence[int] | None = None,
        warm: npt.NDArray[np.float32] | None = None,
    ) -> dict[str, Any]: ...
    def model_calls_per_candidate(self, blocks: int) -> int: ...
    names: tuple[str, str]
    env: str
    image_size: int
    latent_dim: int
    action_dim: int
    block_dim: int
    blocks_per_output: int
    engine: str
    device: str
    run_dir: str
    config_json: str
    action_mean: npt.NDArray[np.float32]
    action_std: npt.NDArray[np.float32]

class Env:
    def __init__(self, name: str) -> None: ...
    def reset(self, seed: int) -> None: ...
    def reset_to(self, state: npt.NDArray[np.float32], goal_state: npt.NDArray[np.float32]) -> None: ...
    def step(self, action: npt.NDArray[np.float32]) -> bool: ...
    def state(self) -> npt.NDArray[np.float32]: ...
    def goal_state(self) -> npt.NDArray[np.float32]: ...
    def set_state(self, state: npt.NDArray[np.float32]) -> None: ...
    def set_goal_state(self, goal_state: npt.NDArray[np.float32]) -> None: ...
    def is_success(self, state: npt.NDArray[np.float32], goal_state: npt.NDArray[np.float32]) -> bool: ...
    def render(self, size: int) -> npt.NDArray[np.uint8]: ...
    def render_state(self, state: npt.NDArray[np.float32], size: int) -> npt.NDArray[np.uint8]: ...
    name: str
    action_dim: int
    state_dim: int
    state_columns: list[tuple[str, int]]
    max_episode_steps: int
    policies: list[str]

class Clips:
    def __len__(self) -> int: ...
    batches_per_epoch: int
    def batch(self, step: int) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]: ...

class Dataset:
    def __init__(self, dir: str | PathLike) -> None: ...
    def __len__(self) -> int: ...
    dir: str
    meta_json: str
    column_files: list[tuple[str, str]]
    episodes: int
    image_size: int
    action_dim: int
    action_stats: tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]
    def episode_rows(self, e: int) -> tuple[int, int]: ...
    def state(self, r: int) -> npt.NDArray[np.float32]: ...
    def eval_pairs(self, n: int = 50, seed: int = 42) -> list[tuple[int, int]]: ...
    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple[list[int], list[int]]: ...
    def clips(self, num_steps: int, batch_size: int, *, seed: int = 0, frameskip: int = 5, episodes: list[int] | None = None) -> Clips: ...
