"""The Ray example: eval shards as Ray tasks on local workers, merged by `fastlewm merge`,
equal episode for episode to one unsharded `fastlewm eval`."""

import json
import os
import subprocess
import sys

from conftest import ROOT, cli, need

EVAL = ["--episodes", "4", "--samples", "10", "--iterations", "2", "--elites", "2"]


def test_ray_shards_merge_into_the_unsharded_eval(run_dir, dataset_dir, tmp_path):
    need("ray")
    whole = tmp_path / "whole.json"
    cli("eval", "--run", str(run_dir), "--data", str(dataset_dir), "--out", str(whole), *EVAL)
    merged = tmp_path / "merged.json"
    example = os.path.join(ROOT, "examples", "python", "eval_ray.py")
    done = subprocess.run(
        [sys.executable, example, "--run", str(run_dir), "--data", str(dataset_dir), "--shards", "3",
         "--num-cpus", "2", "--out", str(merged), "--", *EVAL],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "| two-room | fast-lewm | full | cem |" in done.stdout
    a, b = json.loads(whole.read_text()), json.loads(merged.read_text())
    assert b["per_episode"] == a["per_episode"]
    assert (b["episodes"], b["successes"], b["success_rate"]) == (a["episodes"], a["successes"], a["success_rate"])
    assert sorted(p.name for p in tmp_path.glob("merged.shard-*")) == [f"merged.shard-{k}-of-3.json" for k in (1, 2, 3)]
