"""The paper's four environments as gymnasium environments, simulated in Rust.

Registered on ``import fastlewm`` (when gymnasium is installed) as ``fastlewm/TwoRoom-v0``,
``fastlewm/PushT-v0``, ``fastlewm/Reacher-v0`` and ``fastlewm/Cube-v0``. Observations are
stable-worldmodel-style dicts: ``pixels`` and ``goal`` (uint8 frames), ``state`` and
``goal_state`` (the flat state vectors), and the env's state columns by name (e.g.
``proprio``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _fastlewm

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError:  # gymnasium is optional: the classes below need it, the rest does not.
    gym = None

#: gymnasium id -> registry name.
ENV_IDS = {
    "fastlewm/TwoRoom-v0": "two-room",
    "fastlewm/PushT-v0": "pusht",
    "fastlewm/Reacher-v0": "reacher",
    "fastlewm/Cube-v0": "cube",
}

_Base = gym.Env if gym is not None else object


class FastlewmEnv(_Base):  # type: ignore[misc, valid-type]
    """One of fastlewm's simulators as a ``gymnasium.Env``.

    env: registry name (``two-room``, ``pusht``, ``reacher``, ``cube``). image_size: side of
    the observed frames (64 as our presets, 224 as the paper's). render_size: side of
    ``render()``'s frame (default image_size). Reward 1 and ``terminated`` once the env's
    success test holds; the time limit of the registration is the data policy's episode length.
    ``reset(options={"state": s, "goal_state": g})`` starts at a given state and goal, as
    the evaluation protocol does.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, env: str = "two-room", image_size: int = 64, render_mode: str | None = "rgb_array", render_size: int | None = None):
        if gym is None:
            raise ImportError("fastlewm's gymnasium environments need gymnasium: pip install gymnasium")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: fastlewm's envs render 'rgb_array' only")
        self.core = _fastlewm.Env(env)
        self.image_size = int(image_size)
        self.render_size = int(render_size or image_size)
        self.render_mode = render_mode
        # Refuse a bad size now rather than at the first observation.
        self.core.render(self.image_size)
        self.core.render(self.render_size)
        n, s = self.core.state_dim, self.image_size
        frame = spaces.Box(0, 255, (s, s, 3), np.uint8)
        vector = spaces.Box(-np.inf, np.inf, (n,), np.float32)
        fields = {"pixels": frame, "goal": frame, "state": vector, "goal_state": vector}
        for name, width in self.core.state_columns:
            fields.setdefault(name, spaces.Box(-np.inf, np.inf, (width,), np.float32))
        self.observation_space = spaces.Dict(fields)
        self.action_space = spaces.Box(-1.0, 1.0, (self.core.action_dim,), np.float32)
        self._goal_frame: np.ndarray | None = None

    @property
    def name(self) -> str:
        return self.core.name

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "state" in options or "goal_state" in options:
            if "state" not in options or "goal_state" not in options:
                raise ValueError("reset options need both 'state' and 'goal_state'")
            self.core.reset_to(self._vector(options["state"], "state"), self._vector(options["goal_state"], "goal_state"))
        else:
            self.core.reset(int(self.np_random.integers(0, 2**63 - 1)))
        self._goal_frame = None
        return self._obs(), {"success": False}

    def step(self, action: Any):
        a = np.ascontiguousarray(np.asarray(action, dtype=np.float32).reshape(-1))
        success = self.core.step(a)
        return self._obs(), float(success), bool(success), False, {"success": bool(success)}

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self.core.render(self.render_size)

    def set_state(self, state: Any, goal_state: Any = None) -> None:
        """Restores a state (from ``obs["state"]`` or a dataset row), and the goal if given."""
        self.core.set_state(self._vector(state, "state"))
        if goal_state is not None:
            self.core.set_goal_state(self._vector(goal_state, "goal_state"))
            self._goal_frame = None

    def is_success(self) -> bool:
        return self.core.is_success(self.core.state(), self.core.goal_state())

    def _vector(self, v: Any, what: str) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(v, dtype=np.float32).reshape(-1))

    def _obs(self) -> dict:
        state, goal = self.core.state(), self.core.goal_state()
        if self._goal_frame is None:
            self._goal_frame = self.core.render_state(goal, self.image_size)
        obs = {
            "pixels": self.core.render(self.image_size),
            "goal": self._goal_frame.copy(),
            "state": state,
            "goal_state": goal,
        }
        start = 0
        for name, width in self.core.state_columns:
            obs.setdefault(name, state[start : start + width])
            start += width
        return obs


def register() -> None:
    """Registers the four environments with gymnasium (done on ``import fastlewm``)."""
    if gym is None:
        return
    for env_id, name in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        steps = _fastlewm.Env(name).max_episode_steps
        gym.register(id=env_id, entry_point="fastlewm.envs:FastlewmEnv", kwargs={"env": name}, max_episode_steps=steps)
