"""LeWM's evaluation protocol split into shards that run as Ray tasks, merged into one report.

    python examples/python/eval_ray.py --run RUN --data DIR --shards 4 --out report.json
        [--address auto] [--num-cpus 2] [--cpus-per-shard 1] [-- EVAL FLAGS...]

Each task runs ``fastlewm eval --shard K/N`` (every flag after ``--`` is passed on, e.g.
``--episodes 50 --beta 1``), writes its JSON report, and returns it; the driver writes them
next to ``--out`` and joins them with ``fastlewm merge``, which checks that every shard of the
same evaluation is there once. The merged report is episode for episode the unsharded one.
Without ``--address`` Ray starts local workers (``--num-cpus`` of them); with
``--address auto`` (or ``ray://HOST:10001``) the same code runs on a Ray cluster, whose nodes
need the fastlewm binary (``FASTLEWM_BIN``, else ``fastlewm`` on PATH, else this checkout's
target/release/fastlewm) and the run and dataset at the same paths.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys

import ray

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def fastlewm_bin() -> str:
    return os.environ.get("FASTLEWM_BIN") or shutil.which("fastlewm") or os.path.join(ROOT, "target", "release", "fastlewm")


@ray.remote
def eval_shard(binary: str, run: str, data: str, shard: str, extra: list) -> dict:
    """One shard's `fastlewm eval`, its report returned (written to a node-local file first)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "shard.json")
        cmd = [binary, "eval", "--run", run, "--data", data, "--shard", shard, "--out", out, *extra]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"shard {shard}: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")
        with open(out) as f:
            return json.load(f)


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--shards", type=int, default=4)
    p.add_argument("--out", required=True, help="the merged report (shard reports go beside it)")
    p.add_argument("--address", help="a Ray cluster (auto, ray://HOST:PORT); default: local workers")
    p.add_argument("--num-cpus", type=int, default=None, help="local workers' CPUs (default: all)")
    p.add_argument("--cpus-per-shard", type=float, default=1.0)
    args = p.parse_args(argv)

    binary = fastlewm_bin()
    if args.address:
        ray.init(address=args.address, log_to_driver=False)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        task = eval_shard.options(num_cpus=args.cpus_per_shard)
        run, data = os.path.abspath(args.run), os.path.abspath(args.data)
        futures = [task.remote(binary, run, data, f"{k}/{args.shards}", extra) for k in range(1, args.shards + 1)]
        reports = ray.get(futures)
    finally:
        ray.shutdown()
    base = os.path.splitext(os.path.abspath(args.out))[0]
    paths = []
    for k, report in enumerate(reports, start=1):
        path = f"{base}.shard-{k}-of-{args.shards}.json"
        with open(path + ".tmp", "w") as f:
            json.dump(report, f, indent=2)
        os.replace(path + ".tmp", path)
        paths.append(path)
    merged = subprocess.run([binary, "merge", *paths, "--out", args.out], capture_output=True, text=True)
    sys.stdout.write(merged.stdout)
    if merged.returncode != 0:
        raise SystemExit(merged.stderr.strip())


if __name__ == "__main__":
    main()
