"""CEMSolver: stable-worldmodel's solver protocol with the CEM loop in Rust, alone and inside
SWM's own World / WorldModelPolicy evaluation loop."""

from types import SimpleNamespace

import numpy as np
import pytest

import fastlewm
from conftest import need


@pytest.fixture(scope="module")
def model(run_dir):
    return fastlewm.WorldModel.load(run_dir)


def configured(model, **kw):
    solver = fastlewm.CEMSolver(model, **{"num_samples": 24, "n_steps": 3, "topk": 4, **kw})
    space = SimpleNamespace(shape=(2, model.action_dim))
    solver.configure(action_space=space, n_envs=2, config=SimpleNamespace(horizon=5, action_block=5))
    return solver


def info_for(ds, rows):
    px = ds.columns["pixels"]
    starts, goals = zip(*rows)
    return {"pixels": np.stack([px[s] for s in starts])[:, None], "goal": np.stack([px[g] for g in goals])[:, None]}


def test_solve_shapes_seeds_and_protocol(model, dataset_dir):
    ds = fastlewm.Dataset(dataset_dir)
    info = info_for(ds, ds.eval_pairs(2, 42))
    solver = configured(model)
    assert (solver.horizon, solver.action_dim, solver.n_envs) == (5, 10, 2)
    out = solver(info)
    assert out["actions"].shape == (2, 5, 10) and isinstance(out["actions"], np.ndarray)
    assert len(out["costs"]) == 2 and out["best_cost"].shape == (2, 3)
    assert out["var"][0].shape == (2, 5, 10)
    again = configured(model).solve(info)
    np.testing.assert_array_equal(again["actions"], out["actions"])
    # A later solve draws other samples (SWM's CEM keeps one generator across solves).
    assert not np.array_equal(solver.solve(info)["actions"], out["actions"])


def test_solve_is_the_rust_cem(model, dataset_dir):
    """Env 0 of the first solve is model.plan with the solver's seed, from the same latents."""
    ds = fastlewm.Dataset(dataset_dir)
    info = info_for(ds, ds.eval_pairs(2, 42))
    solver = configured(model)
    out = solver.solve(info)
    z = model.encode(info["pixels"][:, 0])
    g = model.encode(info["goal"][:, 0])
    ref = model.plan(z[0], g[0], samples=24, iterations=3, elites=4, seed=solver.seed * 1_000_003)
    np.testing.assert_array_equal(out["actions"][0], ref["plan"])


def test_init_action_warm_starts_the_mean(model, dataset_dir):
    ds = fastlewm.Dataset(dataset_dir)
    info = info_for(ds, ds.eval_pairs(2, 42))
    init = np.full((2, 3, 10), 0.7, np.float32)
    cold = configured(model, n_steps=1).solve(info)
    warm = configured(model, n_steps=1).solve(info, init_action=init)
    assert not np.array_equal(cold["actions"], warm["actions"])
    with pytest.raises(ValueError, match="init_action of shape"):
        configured(model).solve(info, init_action=np.zeros((2, 7, 10), np.float32))


def test_torch_in_torch_out(model, dataset_dir):
    torch = need("torch")
    ds = fastlewm.Dataset(dataset_dir)
    info = {k: torch.from_numpy(v) for k, v in info_for(ds, ds.eval_pairs(2, 42)).items()}
    out = configured(model, n_steps=1).solve(info)
    assert isinstance(out["actions"], torch.Tensor) and out["actions"].shape == (2, 5, 10)


def test_mismatched_settings_are_refused(model):
    solver = fastlewm.CEMSolver(model)
    with pytest.raises(ValueError, match="blocks of 15"):
        solver.configure(action_space=SimpleNamespace(shape=(1, 3)), n_envs=1, config=SimpleNamespace(horizon=5, action_block=5))
    with pytest.raises(TypeError, match="fastlewm.WorldModel"):
        fastlewm.CEMSolver(object())
    with pytest.raises(KeyError, match="goal"):
        configured(model).solve({"pixels": np.zeros((1, 64, 64, 3), np.uint8)})


def test_swm_world_plans_with_our_solver_on_an_imported_lewm(imported_lewm_run, dataset_dir):
    """stable-worldmodel's own TwoRoom-v1 world and WorldModelPolicy, LeWM's protocol (starts
    and goals 25 steps apart from the dataset, 50 steps), our CEMSolver on an imported LeWM."""
    swm = need("stable_worldmodel")
    from stable_worldmodel.policy import PlanConfig, WorldModelPolicy

    model = fastlewm.WorldModel.load(imported_lewm_run)
    assert model.names[0] == "lewm"
    ds = fastlewm.Dataset(dataset_dir)
    pairs = ds.eval_pairs(4, 42)
    episodes = [int(ds.columns["ep_idx"][s]) for s, _ in pairs]
    steps = [int(ds.columns["step_idx"][s]) for s, _ in pairs]
    world = swm.World("swm/TwoRoom-v1", num_envs=4, image_shape=(64, 64), max_episode_steps=50)
    solver = fastlewm.CEMSolver(model, num_samples=32, n_steps=3, topk=4)
    config = PlanConfig(horizon=5, receding_horizon=5, action_block=5)
    world.set_policy(WorldModelPolicy(solver=solver, config=config, process={"action": model.action_scaler()}))
    callables = [
        {"method": "_set_state", "args": {"state": {"value": "proprio"}}},
        {"method": "_set_goal_state", "args": {"goal_state": {"value": "goal_proprio"}}},
    ]
    result = world.evaluate(dataset=ds, episodes_idx=episodes, start_steps=steps, goal_offset=25, eval_budget=50, callables=callables)
    assert 0.0 <= result["success_rate"] <= 100.0 and result["episode_successes"].shape == (4,)
    assert solver._solves >= 2  # 50 steps at 25 per plan: it replanned


@pytest.mark.parametrize("solver_class,planner", [(fastlewm.ICEMSolver, "icem"), (fastlewm.MPPISolver, "mppi")])
def test_the_other_optimisers_speak_the_same_protocol(model, dataset_dir, solver_class, planner):
    ds = fastlewm.Dataset(dataset_dir)
    info = info_for(ds, ds.eval_pairs(2, 42))
    def make():
        s = solver_class(model, num_samples=16, n_steps=2, topk=4)
        s.configure(action_space=SimpleNamespace(shape=(2, 2)), n_envs=2, config=SimpleNamespace(horizon=5, action_block=5))
        return s
    out = make().solve(info)
    assert out["actions"].shape == (2, 5, 10) and out["best_cost"].shape[0] == 2
    np.testing.assert_array_equal(make().solve(info)["actions"], out["actions"])
    z = model.encode(info["pixels"][:, 0])
    g = model.encode(info["goal"][:, 0])
    settings = {"samples": 16, "iterations": 2, "elites": 4}
    import json
    ref = model._core.optimise(planner, json.dumps(settings), z[0], g[0], seed=make().seed * 1_000_003)
    np.testing.assert_array_equal(out["actions"][0], ref["plan"])
    warm = make().solve(info, init_action=np.full((2, 2, 10), 0.5, np.float32))
    assert not np.array_equal(warm["actions"], out["actions"])
    with pytest.raises(ValueError, match="'bogus' is not a setting of the " + planner):
        model._core.optimise(planner, '{"bogus": 1}', z[0], g[0])
    with pytest.raises(ValueError, match="unknown planner 'grad'"):
        model._core.optimise("grad", None, z[0], g[0])
