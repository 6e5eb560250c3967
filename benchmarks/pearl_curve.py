"""VIBMetaSAC's meta-training curve on held-out tasks with PEARL's meta-test protocol, beside Algorithm 2's.

PEARL reports ``AverageReturn_all_test_tasks``: the mean over the test tasks of the last of 3 episodes, the first
2 acting on z drawn from the prior (``num_exp_traj_eval=2``). This script meta-trains one seed with a wall-clock
budget and, at the given env steps, meta-tests on every held-out task with both protocols
(``MetaEvalCallback`` with ``n_exploration_episodes=(2, 1)``), writing after every evaluation (so a run cut by
its budget keeps what it measured) one JSON in the shape that ``benchmarks/table3_report.py`` and
``benchmarks/pearl_curve_report.py`` read::

    benchmarks/results/table3_runs/<family>_VIBMetaSAC_seed<k>.json
    {"method", "env_id", "seed", "config", "command", "machine", "date", "commit", "complete",
     "curve": [{"env_steps", "return" (PEARL protocol), "algorithm2_return", ...}, ...]}

    python benchmarks/pearl_curve.py --env HalfCheetahVel-v0 --seed 0 --budget-minutes 80

The config is the family's in ``benchmarks/meta_configs.py`` (PEARL's config for the closest PEARL task, scaled
to one CPU core; the sample-efficiency benchmark runs the same); ``--gradient-steps`` changes the updates per
iteration and ``--meta-kwargs`` any other VIBMetaSAC argument (both are recorded in the JSON's ``config``). What a
family costs per env step and per update here, and the budgets that follow, are in
``benchmarks/results/table3_notes.md``. ``--config pearl`` takes the family's PEARL preset instead
(``sb3_vib.envs.presets``: PEARL's nets, batches and updates per iteration) and ``--device cuda`` puts the networks
on a GPU: the paper's scale on a bigger machine, e.g. PEARL's humanoid-dir budget::

    python benchmarks/pearl_curve.py --env HumanoidDir-v0 --config pearl --device cuda --env-steps 2700000 \
        --eval-every 100000 --budget-minutes 2880
"""

from __future__ import annotations

import argparse
import copy
import datetime
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

sys.path.insert(0, str(Path(__file__).resolve().parent))
from meta_configs import META_CONFIGS, meta_config, pearl_config
from sample_efficiency import machine
from table3_record import run_path

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC
from sb3_vib.callbacks import MetaEvalCallback

RESULTS = Path(__file__).resolve().parent / "results" / "table3_runs"


def eval_schedule(first: int, budget: int, every: int) -> list[int]:
    """Denser early (the initial collection ends at ``first``), then every ``every`` env steps."""
    early = [first, first + every // 4, first + every // 2]
    return sorted({*early, *range(first + every, budget + 1, every)})


class CurveCallback(BaseCallback):
    """Meta-tests at the scheduled env steps (both protocols), writes the run's JSON, stops at the deadline."""

    def __init__(
        self, meta_eval: MetaEvalCallback, schedule: list[int], deadline: float, record: dict[str, Any], path: Path
    ):
        super().__init__()
        self.meta_eval, self.schedule, self.deadline, self.record = meta_eval, list(schedule), deadline, record
        self.path = path
        self.start = time.time()

    def _init_callback(self) -> None:
        self.meta_eval.init_callback(self.model)

    def _on_step(self) -> bool:
        due = [step for step in self.schedule if step <= self.num_timesteps]
        if due:  # one evaluation, however many scheduled steps this env step passed
            self.schedule = self.schedule[len(due) :]
            self.add_point()
        return time.time() < self.deadline

    def add_point(self) -> None:
        t0 = time.time()
        self.meta_eval.evaluate()
        by_protocol = {r.protocol: r for r in self.meta_eval.last_results}
        pearl, algorithm2 = by_protocol["pearl_exp2"], by_protocol["algorithm2"]
        self.record["curve"].append(
            {
                "env_steps": int(self.num_timesteps),
                "updates": int(self.model._n_updates),
                "wall_s": round(t0 - self.start, 1),
                "eval_s": round(time.time() - t0, 1),
                "return": pearl.adapted_return,
                "return_ci95": float(pearl.curve_ci95[-1]),
                "algorithm2_return": algorithm2.adapted_return,
                "pearl_curve": pearl.curve.tolist(),
                "algorithm2_curve": algorithm2.curve.tolist(),
                "algorithm2_curve_ci95": algorithm2.curve_ci95.tolist(),
            }
        )
        write(self.record, self.path)


def write(record: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1))
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HalfCheetahVel-v0", choices=sorted(META_CONFIGS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget-minutes", type=float, default=80.0, help="wall-clock budget of the training")
    parser.add_argument("--env-steps", type=int, default=500_000, help="env-step budget")
    parser.add_argument("--eval-every", type=int, default=40_000, help="env steps between meta-tests")
    parser.add_argument("--gradient-steps", type=int, default=None, help="updates per iteration (config's)")
    parser.add_argument("--meta-kwargs", type=json.loads, default={}, help="JSON overrides of VIBMetaSAC kwargs")
    parser.add_argument(
        "--config",
        choices=("cpu", "pearl"),
        default="cpu",
        help="cpu: benchmarks/meta_configs.py's CPU-scaled config; pearl: the family's PEARL preset (a GPU's sizes)",
    )
    parser.add_argument("--device", default="cpu", help="torch device of the networks (e.g. cuda)")
    parser.add_argument("--models", type=Path, default=Path("pearl_curve_models"), help="folder for the final .zip")
    parser.add_argument("--runs-dir", type=Path, default=RESULTS, help="folder of the run JSON")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    cfg = meta_config(args.env) if args.config == "cpu" else pearl_config(args.env)
    kwargs = cfg["meta_kwargs"]
    kwargs.update(args.meta_kwargs)
    if args.gradient_steps is not None:
        kwargs["gradient_steps"] = args.gradient_steps
    env = make_vec_env(args.env, n_envs=cfg["n_envs"], seed=args.seed)
    model = VIBMetaSAC("MlpPolicy", env, seed=args.seed, device=args.device, **copy.deepcopy(kwargs))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    record: dict[str, Any] = {
        "method": "VIBMetaSAC",
        "env_id": args.env,
        "seed": args.seed,
        "config": {
            **kwargs,
            "n_envs": cfg["n_envs"],
            "n_eval_envs": cfg["n_eval_envs"],
            "device": args.device,
            "config_name": args.config,
        },
        "protocol": "return: PEARL's (mean over test tasks of episode 3 after 2 exploration episodes on the prior); "
        "algorithm2_return: the paper's Algorithm 2 (episode 3, z re-inferred after every episode)",
        "command": "python benchmarks/pearl_curve.py " + shlex.join(sys.argv[1:] if argv is None else argv),
        "machine": machine(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": commit,
        "budget_minutes": args.budget_minutes,
        "complete": False,
        "curve": [],
    }
    meta_eval = MetaEvalCallback(
        eval_freq=0,
        n_episodes=3,
        n_exploration_episodes=(2, 1),
        seed=1000 + args.seed,
        n_eval_envs=cfg["n_eval_envs"],
        verbose=1,
    )
    first = kwargs["initial_steps_per_task"] * model.n_train_tasks
    path = run_path(args.env, "VIBMetaSAC", args.seed, args.runs_dir)  # the name table3_report.py reads
    schedule = eval_schedule(first, args.env_steps, args.eval_every)
    callback = CurveCallback(meta_eval, schedule, time.time() + 60 * args.budget_minutes, record, path)
    model.learn(args.env_steps, callback=callback)
    callback.add_point()  # the final model
    record["train"] = {"env_steps": int(model.num_timesteps), "updates": int(model._n_updates)}
    record["complete"] = model.num_timesteps >= args.env_steps
    args.models.mkdir(parents=True, exist_ok=True)
    model.save(args.models / f"vibmeta_{args.env}_seed{args.seed}.zip")  # for sample_efficiency.py --reevaluate
    print(f"wrote {write(record, path)}")


if __name__ == "__main__":
    main()
