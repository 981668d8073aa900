"""Dataset: memory-mapped columns, episodes, evaluation pairs, split and clip sampling."""

import numpy as np
import pytest

import fastlewm


def test_columns_are_memory_maps(dataset_dir):
    ds = fastlewm.Dataset(dataset_dir)
    assert ds.env == "two-room" and ds.episodes == 20 and ds.image_size == 64 and ds.action_dim == 2
    px = ds.columns["pixels"]
    assert isinstance(px, np.memmap) and px.shape == (len(ds), 64, 64, 3) and px.dtype == np.uint8
    assert ds.columns["action"].shape == (len(ds), 2)
    ep = ds.episode(3)
    assert (ep["ep_idx"] == 3).all() and ep["step_idx"][0] == 0
    r = int(np.flatnonzero(ds.columns["ep_idx"] == 3)[0])
    np.testing.assert_array_equal(ds.state(r), ds.columns["proprio"][r])
    mean, std = ds.action_stats
    np.testing.assert_allclose(mean, np.nanmean(ds.columns["action"], axis=0), rtol=1e-4, atol=1e-5)
    assert "20 episodes" in repr(ds)


def test_eval_pairs_and_split_match_the_protocol(dataset_dir):
    ds = fastlewm.Dataset(dataset_dir)
    pairs = ds.eval_pairs(10, 42)
    assert pairs == ds.eval_pairs(10, 42) and len(pairs) == 10
    ep = ds.columns["ep_idx"]
    assert all(g - s == 25 and ep[g] == ep[s] for s, g in pairs)
    train, val = ds.split(0.1, 0)
    assert sorted(train + val) == list(range(20)) and len(val) == 2


def test_clips_are_seeded_batches(dataset_dir):
    ds = fastlewm.Dataset(dataset_dir)
    clips = ds.clips(3, 4, seed=1)
    frames, actions = clips.batch(0)
    assert frames.shape == (4, 3, 64, 64, 3) and frames.dtype == np.uint8
    assert actions.shape == (4, 3, 10) and actions.dtype == np.float32
    again = ds.clips(3, 4, seed=1).batch(0)
    np.testing.assert_array_equal(again[0], frames)
    np.testing.assert_array_equal(again[1], actions)
    assert len(clips) > 0 and clips.batches_per_epoch >= 1


def test_bad_datasets_raise(tmp_path, dataset_dir):
    with pytest.raises(FileNotFoundError, match="dataset directory not found"):
        fastlewm.Dataset(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(fastlewm.FastlewmError, match="meta.json"):
        fastlewm.Dataset(tmp_path / "empty")
    ds = fastlewm.Dataset(dataset_dir)
    with pytest.raises(ValueError, match="episode 99"):
        ds.episode(99)
    with pytest.raises(ValueError, match="no episode is long enough"):
        ds.clips(200, 4)
    with pytest.raises(ValueError, match="validation fraction"):
        ds.split(1.5)
