"""Wall seconds of one VIBMetaSAC gradient step per family at 1 and at 2 torch threads (``num_threads``), side by
side in one process, at each family's ``meta_configs.py`` config: whether a run that has both cores to itself
goes faster on two threads, and by how much. Run it on an idle machine (a second thread on a busy core waits at
every barrier: ``sb3_vib/common/threads.py``).

    python benchmarks/speed/update_threads.py [--families AntParams-v0 HumanoidDir-v0] [--updates 40] [--rounds 3]

Per family: a model at the config after ``n_train_tasks`` x 200 env steps of ``learn`` (the initial collection,
then iterations at 1 update each: every task's buffer holds transitions), then ``--rounds`` alternating
rounds of ``--updates`` gradient steps at each thread count (after 3 for warm-up); the best round of each is kept.
Writes ``benchmarks/results/update_threads.md`` (its machine line's "(1 thread)" is torch's setting outside the
timed blocks).
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

from stable_baselines3.common.env_util import make_vec_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import common
from meta_configs import meta_config

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC
from sb3_vib.common.threads import torch_threads

THREADS = (1, 2)


def seconds_per_update(env_id: str, n_updates: int, rounds: int) -> dict[int, float]:
    """{threads: best wall seconds per gradient step over ``rounds``}, the counts alternating round by round."""
    cfg = meta_config(env_id)
    kwargs = {**cfg["meta_kwargs"], "initial_steps_per_task": 1, "gradient_steps": 1}
    model = VIBMetaSAC("MlpPolicy", make_vec_env(env_id, n_envs=cfg["n_envs"], seed=0), seed=0, **kwargs)
    model.learn(model.n_train_tasks * 200 + 1)  # a replay buffer to sample from (the timed steps come below)
    best = {t: float("inf") for t in THREADS}
    for _ in range(rounds):
        for threads in THREADS:
            with torch_threads(threads):
                model.train(3, model.batch_size)
                start = time.perf_counter()
                model.train(n_updates, model.batch_size)
                best[threads] = min(best[threads], (time.perf_counter() - start) / n_updates)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--families", nargs="+", default=["Walker2dParams-v0", "AntParams-v0", "HumanoidDir-v0"])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=common.RESULTS / "update_threads.md")
    args = parser.parse_args()
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load = os.getloadavg()[0]
    lines = [
        "# One gradient step at 1 and 2 torch threads",
        "",
        f"Command: `python benchmarks/speed/update_threads.py {' '.join(sys.argv[1:])}`; {date}; "
        f"{common.machine()}; commit {common.git_commit()}; load average {load:.2f} at the start.",
        "",
        "| family | ms / update, 1 thread | ms / update, 2 threads | speed-up |",
        "|---|---|---|---|",
    ]
    for env_id in args.families:
        best = seconds_per_update(env_id, args.updates, args.rounds)
        row = f"| {env_id} | {1e3 * best[1]:.1f} | {1e3 * best[2]:.1f} | {best[1] / best[2]:.2f}x |"
        print(row, flush=True)
        lines.append(row)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
