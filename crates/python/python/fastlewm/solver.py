"""``CEMSolver``: stable-worldmodel's solver protocol with the whole CEM loop in Rust.

It plugs into SWM's ``WorldModelPolicy`` (and so its ``World`` evaluation loop) in place of
SWM's own ``CEMSolver``, with the same defaults (300 samples, 30 iterations, 30 elites,
initial std 1), but every iteration's sampling, costs and elite update run in Rust on a
fastlewm world model, one call per environment with the GIL released.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ._arrays import as_array, current_frames, frames_uint8, is_torch, like
from .model import WorldModel

#: stable-worldmodel's CEM seed when none is given.
DEFAULT_SEED = 1234


class CEMSolver:
    """LeWM's cross-entropy method over z-scored action blocks, on a :class:`WorldModel`.

    Arguments mirror ``stable_worldmodel.solver.CEMSolver``: ``num_samples`` candidates per
    iteration, ``n_steps`` iterations, ``topk`` elites, ``var_scale`` the initial standard
    deviation. ``batch_size`` and ``device`` are accepted for compatibility (the model's
    engine and device decide where it runs). Each solve of each env uses its own seed derived
    from ``seed``, the solve count and the env index, so a run is reproducible.
    """

    def __init__(
        self,
        model: WorldModel,
        batch_size: int = 1,
        num_samples: int = 300,
        var_scale: float = 1.0,
        n_steps: int = 30,
        topk: int = 30,
        device: Any = "cpu",
        seed: int = DEFAULT_SEED,
    ) -> None:
        if not isinstance(model, WorldModel):
            raise TypeError(f"CEMSolver plans with a fastlewm.WorldModel, got {type(model).__name__}")
        self.model = model
        self.batch_size = batch_size
        self.num_samples = int(num_samples)
        self.var_scale = float(var_scale)
        self.n_steps = int(n_steps)
        self.topk = int(topk)
        self.device = device
        self.seed = int(seed)
        self._solves = 0
        self._configured = False
        self._horizon = 5
        self._action_dim = model.block_dim
        self._n_envs = 1

    def configure(self, *, action_space: Any, n_envs: int, config: Any) -> None:
        """Takes the env's (batched) action space and SWM's ``PlanConfig`` (``horizon``,
        ``action_block``). The block length they give must be the model's."""
        shape = tuple(getattr(action_space, "shape", ()) or ())
        per_step = int(np.prod(shape[1:])) if len(shape) > 1 else int(np.prod(shape))
        block = per_step * int(getattr(config, "action_block", 1))
        if block != self.model.block_dim:
            raise ValueError(
                f"the env's actions ({per_step} values x action_block {getattr(config, 'action_block', 1)}) "
                f"make blocks of {block}, but the model takes blocks of {self.model.block_dim} "
                f"({self.model.frameskip} x {self.model.action_dim})"
            )
        self._action_dim = block
        self._horizon = int(config.horizon)
        self._n_envs = int(n_envs)
        self._configured = True

    @property
    def n_envs(self) -> int:
        return self._n_envs

    @property
    def action_dim(self) -> int:
        """Values of one action block (``action_dim * action_block``)."""
        return self._action_dim

    @property
    def horizon(self) -> int:
        return self._horizon

    def __call__(self, *args: Any, **kwargs: Any) -> dict:
        return self.solve(*args, **kwargs)

    def solve(self, info_dict: dict, init_action: Any = None) -> dict:
        """Plans for every env in ``info_dict`` (``pixels`` and ``goal`` frames, ``(n, ...)``
        or ``(n, T, ...)``). ``init_action`` ``(n, k, action_dim)``, ``k <= horizon``, starts
        the mean there (zeros after it). Returns ``actions`` ``(n, horizon, action_dim)``
        z-scored (a torch tensor when the inputs hold torch tensors), ``costs`` (each env's
        mean elite cost of the last iteration), ``mean`` and ``var`` (one array each, as SWM)
        and ``best_cost`` per env and iteration."""
        torch_like, z, g, init = self._inputs(info_dict, init_action)
        n, h, bd = z.shape[0], self._horizon, self._action_dim
        init = np.zeros((n, h, bd), dtype=np.float32) if init is None else init
        actions = np.empty((n, h, bd), dtype=np.float32)
        stds = np.empty((n, h, bd), dtype=np.float32)
        costs, best = [], []
        for i in range(n):
            out = self.model.plan(
                z[i],
                g[i],
                samples=self.num_samples,
                iterations=self.n_steps,
                elites=self.topk,
                horizon=h,
                init_std=self.var_scale,
                seed=self._seed(i),
                init_mean=init[i],
            )
            actions[i] = out["plan"]
            last = np.sort(out["last_costs"])[: self.topk]
            costs.append(float(last.mean()))
            best.append(out["best_cost"])
            elite = out["last_candidates"][np.argsort(out["last_costs"], kind="stable")[: self.topk]]
            stds[i] = elite.std(axis=0, ddof=1) if self.topk > 1 else 0.0
        self._solves += 1
        return {
            "actions": like(actions, torch_like),
            "costs": costs,
            "mean": [like(actions.copy(), torch_like)],
            "var": [like(stds, torch_like)],
            "best_cost": np.stack(best),
        }

    def _inputs(self, info_dict: dict, init_action: Any) -> tuple:
        """``(torch_like, z, goal latents, start)``: the envs' latents and ``init_action``
        padded with zeros to ``(n, horizon, block)`` (None when not given)."""
        torch_like = any(is_torch(v) for v in info_dict.values()) or is_torch(init_action)
        z = self._encode(info_dict, "pixels")
        g = self._encode(info_dict, "goal")
        n = z.shape[0]
        if g.shape[0] != n:
            raise ValueError(f"info_dict holds {n} current frames but {g.shape[0]} goal frames")
        if init_action is None:
            return torch_like, z, g, None
        h, bd = self._horizon, self._action_dim
        given = as_array(init_action, np.float32, "init_action")
        if given.ndim != 3 or given.shape[0] != n or given.shape[1] > h or given.shape[2] != bd:
            raise ValueError(f"init_action of shape {given.shape}: expected ({n}, k <= {h}, {bd})")
        start = np.zeros((n, h, bd), dtype=np.float32)
        start[:, : given.shape[1]] = given
        return torch_like, z, g, start

    def _seed(self, env_index: int) -> int:
        return (self.seed * 1_000_003 + self._solves * 10_007 + env_index) % (1 << 63)

    def _encode(self, info: dict, key: str) -> np.ndarray:
        if key not in info:
            raise KeyError(f"info_dict has no '{key}' frames to plan from")
        return self.model.encode(frames_uint8(current_frames(info[key]), self.model.image_size, key))


class _OptimiserSolver(CEMSolver):
    """SWM's solver protocol over one of the planner's other optimisers (crates/plan), the
    whole solve in Rust. ``init_action`` is their warm start (iCEM and MPPI start their mean
    there, as under ``eval --receding-horizon``)."""

    planner = ""

    def __init__(self, model: WorldModel, *, seed: int = DEFAULT_SEED, **settings: Any) -> None:
        super().__init__(model, seed=seed)
        #: The optimiser's settings by the names docs/planners.md gives them.
        self.settings = {k: v for k, v in settings.items() if v is not None}

    def solve(self, info_dict: dict, init_action: Any = None) -> dict:
        torch_like, z, g, warm = self._inputs(info_dict, init_action)
        n, h, bd = z.shape[0], self._horizon, self._action_dim
        settings = json.dumps({**self.settings, "horizon": h})
        actions = np.empty((n, h, bd), dtype=np.float32)
        best = []
        for i in range(n):
            out = self.model._core.optimise(
                self.planner,
                settings,
                z[i],
                g[i],
                seed=self._seed(i),
                beta=self.model.beta,
                hops=self.model.consistency_blocks,
                warm=None if warm is None else warm[i],
            )
            actions[i] = out["plan"]
            best.append(out["best_cost"])
        self._solves += 1
        return {
            "actions": like(actions, torch_like),
            "costs": [float(b[-1]) for b in best],
            "mean": [like(actions.copy(), torch_like)],
            "best_cost": np.stack(best),
        }


class ICEMSolver(_OptimiserSolver):
    """iCEM (docs/planners.md): coloured noise, elites kept across iterations, a decaying
    sample count and momentum, the defaults of ``eval --planner icem`` (300 samples, 10
    iterations, 30 elites)."""

    planner = "icem"

    def __init__(self, model: WorldModel, num_samples: int = 300, n_steps: int = 10, topk: int = 30, var_scale: float = 1.0,
                 noise_exponent: float = 2.0, keep_elites: float = 0.3, decay: float = 1.25, momentum: float = 0.1,
                 seed: int = DEFAULT_SEED) -> None:
        super().__init__(model, seed=seed, samples=num_samples, iterations=n_steps, elites=topk, init_std=var_scale,
                         noise_exponent=noise_exponent, keep_elites=keep_elites, decay=decay, momentum=momentum)


class MPPISolver(_OptimiserSolver):
    """MPPI (docs/planners.md): the mean moved by exponentially weighted costs, the defaults of
    ``eval --planner mppi`` (300 samples, 30 iterations, temperature 0.5, noise std 1)."""

    planner = "mppi"

    def __init__(self, model: WorldModel, num_samples: int = 300, n_steps: int = 30, topk: int = 30, noise_std: float = 1.0,
                 temperature: float = 0.5, seed: int = DEFAULT_SEED) -> None:
        super().__init__(model, seed=seed, samples=num_samples, iterations=n_steps, elites=topk, noise_std=noise_std,
                         temperature=temperature)
