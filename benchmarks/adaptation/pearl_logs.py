"""PEARL's own meta-test returns at given env steps, read from its published training logs.

PEARL's authors published the training logs behind the paper's figures (``progress.csv`` per task and seed, rlkit's
format) as the results archive linked from the README of ``github.com/katerakelly/oyster``. A copy of that archive
is committed in ``github.com/lujiayou123/visikit`` (commit f30425e481be763d382e4630b819f7fc2e394983, folder
``results_public/pearl/``, 5 seeds per task). This script reads such a folder (``<task>/<seed>/progress.csv``)
and writes, per family that reproduces a PEARL task, the column ``AverageReturn_all_test_tasks`` (PEARL's meta-test
return) at each of the given ``Number of env steps total``, per seed and as the seed mean::

    git clone https://github.com/lujiayou123/visikit && git -C visikit checkout f30425e
    python benchmarks/adaptation/pearl_logs.py --logs visikit/results_public/pearl

writes ``benchmarks/results/pearl_logs.json``, which ``pearl_curve_report.py`` sets beside VIBMetaSAC's curves. A
step between two logged rows is interpolated linearly between them (PEARL logs every 4k-8k env steps). Each
run's ``variant.json`` beside its log holds PEARL's settings at the time (e.g. walker-rand-params: a meta-batch of
10 tasks, 2000 updates per iteration, 3x300 networks); they differ from the CPU configs VIBMetaSAC's curves use.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
import common
from table3_record import run_metadata

DEFAULT_OUT = common.RESULTS / "pearl_logs.json"
SOURCE = (
    "PEARL's published training logs (the results archive linked from github.com/katerakelly/oyster's README), "
    "as committed in github.com/lujiayou123/visikit at f30425e481be763d382e4630b819f7fc2e394983, "
    "results_public/pearl/<task>/<seed>/progress.csv"
)
# the PEARL task each family reproduces (Walker2dVel and AntParams have none)
PEARL_TASKS = {
    "HalfCheetahVel-v0": "half-cheetah-vel",
    "AntFwdBack-v0": "ant-forward-backward",
    "Walker2dParams-v0": "walker-rand-params",
    "HumanoidDir-v0": "humanoid-dir",
}
STEPS_COLUMN, RETURN_COLUMN = "Number of env steps total", "AverageReturn_all_test_tasks"


def read_progress(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, meta-test return) of one rlkit ``progress.csv``, in the order logged."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    missing = {STEPS_COLUMN, RETURN_COLUMN} - set(rows[0] if rows else ())
    if missing:
        raise ValueError(f"{path} has no column {sorted(missing)}: is it a PEARL (rlkit) progress.csv?")
    return np.array([float(r[STEPS_COLUMN]) for r in rows]), np.array([float(r[RETURN_COLUMN]) for r in rows])


def return_at(steps: np.ndarray, returns: np.ndarray, at: int) -> float | None:
    """The logged return at ``at`` env steps (linear between the rows around it); None past the log's end."""
    if at < steps[0] or at > steps[-1]:
        return None
    return float(np.interp(at, steps, returns))


def task_summary(task_dir: Path, at_steps: list[int]) -> dict[str, Any]:
    """Per step: the seed mean, std and each seed's return, over the seeds whose log reaches it."""
    seeds = {p.parent.name: read_progress(p) for p in sorted(task_dir.glob("*/progress.csv"))}
    if not seeds:
        raise SystemExit(f"No <seed>/progress.csv under {task_dir}: give --logs the folder holding the task folders.")
    at = {}
    for step in at_steps:
        values = {seed: return_at(*log, step) for seed, log in seeds.items()}
        known = [v for v in values.values() if v is not None]
        at[str(step)] = {
            "mean": float(np.mean(known)) if known else None,
            "std": float(np.std(known)) if known else None,
            "per_seed": values,
        }
    return {"seeds": sorted(seeds), "last_env_steps": {s: int(log[0][-1]) for s, log in seeds.items()}, "at": at}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=Path, required=True, help="folder of <task>/<seed>/progress.csv")
    parser.add_argument("--steps", type=int, nargs="+", default=[500_000, 1_000_000], help="env steps to read at")
    parser.add_argument("--source", default=SOURCE, help="where the logs come from (written into the JSON)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    families = {env: {"pearl_task": t, **task_summary(args.logs / t, args.steps)} for env, t in PEARL_TASKS.items()}
    command = "python benchmarks/adaptation/pearl_logs.py " + " ".join(sys.argv[1:] if argv is None else argv)
    record = {
        "source": args.source,
        "column": f"{RETURN_COLUMN} at {STEPS_COLUMN} (linear between logged rows)",
        **run_metadata(command),
        "families": families,
    }
    args.out.write_text(json.dumps(record, indent=1) + "\n")
    for env, fam in families.items():
        means = ", ".join(f"{v['mean']:.1f} at {int(s):,}" for s, v in fam["at"].items() if v["mean"] is not None)
        print(f"{env} ({fam['pearl_task']}, {len(fam['seeds'])} seeds): {means}")
    print(f"wrote {args.out}")


def anchors(env_id: str, path: Path = DEFAULT_OUT) -> list[tuple[int, float]]:
    """(env steps, PEARL's seed-mean return) for ``env_id`` from ``pearl_logs.json``; [] for a family PEARL has no
    task for, or where the file is absent."""
    if not path.exists():
        return []
    family = json.loads(path.read_text())["families"].get(env_id)
    if family is None:
        return []
    return [(int(s), round(v["mean"], 1)) for s, v in family["at"].items() if v["mean"] is not None]


if __name__ == "__main__":
    main()
