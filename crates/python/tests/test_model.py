"""WorldModel: loading, encode, predict, costs, plan, get_cost, and bad input."""

import numpy as np
import pytest

import fastlewm
from conftest import need


@pytest.fixture(scope="module")
def model(run_dir):
    return fastlewm.WorldModel.load(run_dir)


def frames(n, size=64, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_load_reports_the_run(model, run_dir):
    assert model.names == ("fast-lewm", "full")
    assert (model.env, model.image_size, model.action_dim, model.frameskip) == ("two-room", 64, 2, 5)
    assert model.block_dim == 10 and model.latent_dim > 0
    assert model.engine == "fastlewm" and model.run_dir == str(run_dir)
    assert model.config["env"] == "two-room"
    assert model.action_std.shape == (2,) and (model.action_std > 0).all()
    assert "fast-lewm/full" in repr(model)
    assert fastlewm.kernels() in ("avx512", "avx2", "portable")


def test_encode_is_deterministic_and_batch_independent(model):
    f = frames(3)
    z = model.encode(f)
    assert z.shape == (3, model.latent_dim) and z.dtype == np.float32
    np.testing.assert_allclose(model.encode(f[1]), z[1:2], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(model.encode(f), z)


def test_swm_float_layout_encodes_like_uint8(model):
    f = frames(2, seed=1)
    mean = np.array([0.485, 0.456, 0.406], np.float32)
    std = np.array([0.229, 0.224, 0.225], np.float32)
    chw = ((f.astype(np.float32) / 255.0 - mean) / std).transpose(0, 3, 1, 2)
    np.testing.assert_array_equal(model.encode(chw), model.encode(f))
    np.testing.assert_array_equal(model.encode(f.transpose(0, 3, 1, 2).copy()), model.encode(f))


def test_predict_shapes_and_broadcast(model):
    z = model.encode(frames(1))
    blocks = np.random.default_rng(2).standard_normal((4, 5, model.block_dim)).astype(np.float32)
    out = model.predict(z, blocks)
    assert out.shape == (4, 5, model.latent_dim)
    per = model.predict(np.repeat(z, 4, axis=0), blocks)
    np.testing.assert_allclose(out, per, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(model.predict(z[0], blocks[0]), out[:1], rtol=1e-5, atol=1e-5)


def test_costs_are_the_terminal_distance(model):
    z0, goal = model.encode(frames(2, seed=3))
    c = np.random.default_rng(4).standard_normal((6, 5, model.block_dim)).astype(np.float32)
    costs = model.costs(z0, goal, c)
    zhat = model.predict(z0, c)[:, -1]
    np.testing.assert_allclose(costs, ((zhat - goal) ** 2).sum(-1), rtol=1e-4)


def test_get_cost_equals_the_rust_planners_costs(model):
    """The planner's own costs of its last CEM iteration, recomputed through stable-
    worldmodel's get_cost path (expanded info dict, frame decoding, encoding, caching)."""
    f = frames(2, seed=5)
    # One frame per call, as get_cost encodes them (the encoder's sums depend on the batch).
    z = [model.encode(f[0])[0], model.encode(f[1])[0]]
    out = model.plan(z[0], z[1], samples=16, iterations=3, elites=4, seed=7)
    assert out["plan"].shape == (5, model.block_dim) and out["best_cost"].shape == (3,)
    cands = out["last_candidates"][None]  # (B=1, S, H, block)
    info = {
        "pixels": np.repeat(f[None, 0:1, None], 16, axis=1),  # (B, S, T=1, H, W, 3)
        "goal": np.repeat(f[None, 1:2, None], 16, axis=1),
    }
    costs = model.get_cost(info, cands)
    assert costs.shape == (1, 16)
    np.testing.assert_array_equal(costs[0], out["last_costs"])
    assert info["emb"].shape == (1, model.latent_dim)  # cached for the next iteration
    np.testing.assert_array_equal(model.get_cost(info, cands), costs)


def test_get_cost_speaks_torch_when_given_torch(model):
    torch = need("torch")
    f = torch.from_numpy(frames(2, seed=11))
    info = {"pixels": f[:1, None, None].expand(1, 3, 1, 64, 64, 3), "goal": f[1:, None, None].expand(1, 3, 1, 64, 64, 3)}
    cands = torch.zeros(1, 3, 5, model.block_dim)
    costs = model.get_cost(info, cands)
    assert isinstance(costs, torch.Tensor) and costs.shape == (1, 3)
    assert isinstance(model.encode(f), torch.Tensor)


def test_plan_is_seeded_and_warm_startable(model):
    z0, goal = model.encode(frames(2, seed=6))
    a = model.plan(z0, goal, samples=12, iterations=2, elites=3, seed=1)
    b = model.plan(z0, goal, samples=12, iterations=2, elites=3, seed=1)
    c = model.plan(z0, goal, samples=12, iterations=2, elites=3, seed=2)
    np.testing.assert_array_equal(a["plan"], b["plan"])
    assert not np.array_equal(a["plan"], c["plan"])
    init = np.full((5, model.block_dim), 0.5, np.float32)
    w = model.plan(z0, goal, samples=12, iterations=1, elites=3, seed=1, init_mean=init)
    np.testing.assert_array_equal(w["last_candidates"][0], init)
    acts = model.to_env_actions(a["plan"])
    assert acts.shape == (25, 2)
    np.testing.assert_allclose(acts[0], a["plan"][0, :2] * model.action_std + model.action_mean, rtol=1e-6)


def test_self_consistency_adds_to_the_cost(run_dir):
    m0 = fastlewm.WorldModel.load(run_dir)
    m1 = fastlewm.WorldModel.load(run_dir, beta=0.5)
    z0, goal = m0.encode(frames(2, seed=8))
    c = np.random.default_rng(9).standard_normal((5, 5, m0.block_dim)).astype(np.float32)
    assert (m1.costs(z0, goal, c) >= m0.costs(z0, goal, c) - 1e-6).all()
    bad = fastlewm.WorldModel.load(run_dir, beta=0.5, consistency_blocks=[2, 2])
    with pytest.raises(ValueError, match="adding up to the horizon"):
        bad.costs(z0, goal, c)


def test_burn_engine_agrees_with_the_fused(run_dir):
    fused = fastlewm.WorldModel.load(run_dir)
    burn = fastlewm.WorldModel.load(run_dir, engine="burn")
    assert burn.engine == "burn"
    f = frames(2, seed=10)
    np.testing.assert_allclose(burn.encode(f), fused.encode(f), rtol=1e-3, atol=1e-4)


def test_lewm_runs_through_the_same_api(lewm_run_dir):
    m = fastlewm.WorldModel.load(lewm_run_dir)
    assert m.names[0] == "lewm"
    z = m.encode(frames(1))
    out = m.plan(z[0], z[0], samples=8, iterations=1, elites=2)
    assert out["plan"].shape == (5, m.block_dim)


def test_bad_input_raises_python_exceptions(model, tmp_path, run_dir):
    with pytest.raises(FileNotFoundError, match="run directory not found"):
        fastlewm.WorldModel.load(tmp_path / "nope")
    with pytest.raises(ValueError, match="unknown|engine"):
        fastlewm.WorldModel.load(run_dir, engine="tpu")
    (tmp_path / "empty").mkdir()
    with pytest.raises(fastlewm.FastlewmError, match="config.json"):
        fastlewm.WorldModel.load(tmp_path / "empty")
    with pytest.raises(ValueError, match="does not resize"):
        model.encode(frames(1, size=32))
    with pytest.raises(TypeError, match="uint8 or float"):
        model.encode(np.zeros((1, 64, 64, 3), np.int64))
    with pytest.raises(ValueError, match="expected frames"):
        model.encode(np.zeros((64, 64), np.uint8))
    z = model.encode(frames(1))
    with pytest.raises(ValueError, match="action candidates of shape"):
        model.predict(z, np.zeros((2, 5, 3), np.float32))
    with pytest.raises(ValueError, match="z of shape"):
        model.predict(np.zeros(3, np.float32), np.zeros((2, 5, model.block_dim), np.float32))
    with pytest.raises(ValueError, match="elites"):
        model.plan(z[0], z[0], samples=4, elites=8)
    with pytest.raises(ValueError, match="init_mean"):
        model.plan(z[0], z[0], samples=4, elites=2, init_mean=np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="action_candidates of shape"):
        model.get_cost({"pixels": frames(1), "goal": frames(1)}, np.zeros((1, 4, 5), np.float32))
    with pytest.raises(KeyError, match="goal"):
        model.get_cost({"pixels": frames(1)}, np.zeros((1, 4, 5, model.block_dim), np.float32))
