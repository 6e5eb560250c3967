"""CPU cost of VIBMetaSAC's meta-training per family at its ``meta_configs.py`` config, and the budgets that follow.

    python benchmarks/adaptation/family_budgets.py [--families Walker2dVel-v0 AntFwdBack-v0 ...] [--updates 30]

Per family, in one process with 1 torch thread, CPU time (``time.process_time``, so other jobs on the machine
slow the wall clock but not the figures):

- collection: two iterations of the config's schedule (after the initial collection, shortened to one episode
  per train task), env steps per CPU second, with the policy forward, buffer writes and posterior sampling;
- one gradient step at the config (meta-batch, batches, nets), the mean of ``--updates`` after 3 for warm-up;
- one meta-test (``pearl_curve.py``'s: PEARL's protocol and Algorithm 2, 3 episodes each) on ``n_eval_envs``
  test tasks, scaled to every test task and to full 200-step episodes (an untrained walker falls early, a
  trained one does not), so an upper bound.

From those: the minutes that ``--env-steps`` (500k) env steps need on one core with ``pearl_curve.py``'s
meta-test schedule (every 40k env steps), and the env steps that fit in 2 h, at the config's updates per
iteration and at 800 (0.4 updates per env step, the HalfCheetahVel config's). CPU time measured beside other jobs
overstates what a run with a core of its own takes, so these are scaled by the ratio of a committed HalfCheetahVel
run's wall clock (``--reference``) to what the HalfCheetahVel row predicts for that run.

Writes the measurements to ``benchmarks/results/family_budgets.json`` and replaces the section "VIBMetaSAC budgets
per family" of ``--notes`` (default ``benchmarks/results/table3_notes.md``); ``--render`` only rewrites the section
from the JSON.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import common
from common import machine
from meta_configs import meta_config
from pearl_curve import eval_schedule
from table3_readme import FAMILIES

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC
from sb3_vib.callbacks import MetaEvalCallback

SECTION = "## VIBMetaSAC budgets per family"
RESULTS = common.RESULTS
JSON = RESULTS / "family_budgets.json"
REFERENCE = RESULTS / "table3_runs" / "HalfCheetahVel_VIBMetaSAC_seed1.json"
HORIZON = 200


class RolloutClock(BaseCallback):
    """CPU seconds and env steps of every collect_rollouts call (one iteration each); stops learn() after
    ``n_rollouts`` of them."""

    def __init__(self, n_rollouts: int) -> None:
        super().__init__()
        self.n_rollouts = n_rollouts
        self.rollouts: list[tuple[float, int]] = []

    def _on_rollout_start(self) -> None:
        self._start = (time.process_time(), self.model.num_timesteps)

    def _on_rollout_end(self) -> None:
        cpu, steps = self._start
        self.rollouts.append((time.process_time() - cpu, self.model.num_timesteps - steps))

    def _on_step(self) -> bool:
        return len(self.rollouts) < self.n_rollouts


def measure(env_id: str, n_updates: int, seed: int = 0) -> dict[str, Any]:
    cfg = meta_config(env_id)
    kwargs = {**cfg["meta_kwargs"], "initial_steps_per_task": 1}  # one episode per train task
    gradient_steps = kwargs["gradient_steps"]
    model = VIBMetaSAC("MlpPolicy", make_vec_env(env_id, n_envs=cfg["n_envs"], seed=seed), seed=seed, **kwargs)
    model.gradient_steps = 2  # the timed updates come below
    clock = RolloutClock(3)
    model.learn(10**8, callback=clock)
    iterations = clock.rollouts[1:3]  # the first call is the initial collection and the first iteration
    cpu, steps = (sum(x) for x in zip(*iterations, strict=True))
    model.train(3, model.batch_size)
    start = time.process_time()
    model.train(n_updates, model.batch_size)
    update_s = (time.process_time() - start) / n_updates
    meta_eval = MetaEvalCallback(
        eval_freq=0,
        n_episodes=3,
        n_exploration_episodes=(2, 1),
        seed=1000,
        n_eval_envs=cfg["n_eval_envs"],
        n_eval_tasks=cfg["n_eval_envs"],
        verbose=0,
    )
    meta_eval.init_callback(model)
    start = time.process_time()
    meta_eval.evaluate()
    eval_cpu = time.process_time() - start
    eval_steps = sum(int(np.sum(r.episode_lengths)) for r in meta_eval.last_results)
    full_eval_steps = model.n_test_tasks * 3 * HORIZON * len(meta_eval.last_results)
    return {
        "env_id": env_id,
        "obs_dim": model.observation_space.shape[0],
        "n_train": model.n_train_tasks,
        "n_test": model.n_test_tasks,
        "n_envs": cfg["n_envs"],
        "first": cfg["meta_kwargs"]["initial_steps_per_task"] * model.n_train_tasks,
        "gradient_steps": gradient_steps,
        "steps_per_iteration": steps / len(iterations),
        "nominal_steps_per_iteration": nominal_steps_per_iteration(kwargs),
        "collect_sps": steps / cpu,
        "update_s": update_s,
        "eval_s": eval_cpu / eval_steps * full_eval_steps,
    }


def cost(m: dict[str, Any], env_steps: float, updates: float, n_evals: int) -> float:
    """CPU seconds of ``env_steps`` collected env steps, ``updates`` gradient steps and ``n_evals`` meta-tests."""
    return env_steps / m["collect_sps"] + updates * m["update_s"] + n_evals * m["eval_s"]


def nominal_steps_per_iteration(kwargs: dict[str, Any]) -> int:
    """An iteration's env steps when no episode ends early (whole episodes make an early end overshoot)."""
    per_task = kwargs["prior_steps"] + kwargs.get("posterior_context_steps", 0) + kwargs["posterior_steps"]
    return kwargs["tasks_per_iteration"] * per_task


def budget(m: dict[str, Any], env_steps: int, gradient_steps: int, eval_every: int = 40_000) -> float:
    """CPU seconds of ``env_steps`` env steps of pearl_curve.py with ``gradient_steps`` updates per iteration,
    the iterations counted at their nominal steps (a trained walker does not fall, so the most updates)."""
    updates = max(env_steps - m["first"], 0) / m["nominal_steps_per_iteration"] * gradient_steps
    evals = len([s for s in eval_schedule(m["first"], env_steps, eval_every) if s <= env_steps]) + 1
    return cost(m, env_steps, updates, evals)


def fits(m: dict[str, Any], seconds: float, gradient_steps: int) -> int:
    """The env steps whose budget is ``seconds`` (bisection on :func:`budget`), rounded down to 10k."""
    low, high = 0, 10**8
    while high - low > 1000:
        mid = (low + high) // 2
        low, high = (mid, high) if budget(m, mid, gradient_steps) <= seconds else (low, mid)
    return low // 10_000 * 10_000


def calibration(rows: list[dict[str, Any]], run: Path) -> tuple[float, str]:
    """Wall seconds of a committed pearl_curve.py run over what this machine's CPU times predict for it.

    The CPU time of a third process on 2 busy cores overstates what a run that has a core to itself takes (shared
    caches, clock): the HalfCheetahVel row, against a HalfCheetahVel run's own wall clock, gives the factor."""
    cheetah = next((m for m in rows if m["env_id"] == "HalfCheetahVel-v0"), None)
    if cheetah is None or not run.exists():
        return 1.0, "none (no HalfCheetahVel-v0 row or no reference run): the figures are CPU time under load"
    record = json.loads(run.read_text())
    last = record["curve"][-1]
    wall = last["wall_s"] + last["eval_s"]
    factor = wall / cost(cheetah, last["env_steps"], last["updates"], len(record["curve"]))
    note = (
        f"{factor:.2f} = the wall clock of `{run.name}` ({record['command']}, {record['date']}: "
        f"{last['env_steps']:,} env steps, {last['updates']:,} updates, {len(record['curve'])} meta-tests in "
        f"{wall:,.0f} s, two such runs side by side) / what the HalfCheetahVel row predicts for it"
    )
    return factor, note


def section(data: dict[str, Any], env_steps: int, reference: Path) -> str:
    rows = data["rows"]
    factor, note = calibration(rows, reference)
    lines = [
        SECTION,
        "",
        f"Command: `{data['command']}`; {data['date']}; {data['machine']}; load average {data['load']} when it "
        "started; CPU time, 1 torch thread, `nice -n 10`. The measurements are in "
        f"`{JSON.name}`.",
        "",
        __doc__.split("in one process with 1 torch thread,", 1)[1].split("From those:", 1)[0].strip(),
        f"{data['updates']} timed updates per family.",
        "",
        f"Calibration (the minutes and steps columns are CPU time x this factor): {note}.",
        "",
        "| family | obs | train / test tasks | env steps / CPU s (collection) | updates / iteration (env steps: "
        "nominal; measured, untrained) | CPU ms / update | CPU s / meta-test (upper bound) "
        f"| min for {env_steps // 1000}k env steps | env steps "
        "in 2 h | at 800 updates / iteration: min for the same, env steps in 2 h |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in rows:
        at_800 = "(the config's)"
        if m["gradient_steps"] != 800:
            at_800 = f"{factor * budget(m, env_steps, 800) / 60:,.0f} min, {fits(m, 7200 / factor, 800):,}"
        lines.append(
            f"| {m['env_id']} | {m['obs_dim']} | {m['n_train']} / {m['n_test']} | {m['collect_sps']:,.0f} | "
            f"{m['gradient_steps']} ({m['nominal_steps_per_iteration']:,}; {m['steps_per_iteration']:,.0f}) | "
            f"{1e3 * m['update_s']:.1f} | "
            f"{m['eval_s']:.0f} | {factor * budget(m, env_steps, m['gradient_steps']) / 60:,.0f} | "
            f"{fits(m, 7200 / factor, m['gradient_steps']):,} | {at_800} |"
        )
    return "\n".join(lines) + "\n"


def replace_section(path: Path, text: str) -> None:
    old = path.read_text() if path.exists() else ""
    if SECTION in old:
        head, rest = old.split(SECTION, 1)
        tail = rest[rest.find("\n## ") + 1 :] if "\n## " in rest else ""
        old = head.rstrip("\n") + "\n\n" + text + ("\n" + tail if tail else "")
    else:
        old = old.rstrip("\n") + "\n\n" + text
    path.write_text(old.lstrip("\n"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--families", nargs="+", default=FAMILIES)
    parser.add_argument("--updates", type=int, default=30, help="timed gradient steps per family")
    parser.add_argument("--env-steps", type=int, default=500_000)
    parser.add_argument("--notes", type=Path, default=RESULTS / "table3_notes.md")
    parser.add_argument("--reference", type=Path, default=REFERENCE, help="a HalfCheetahVel run, for calibration")
    parser.add_argument("--render", action="store_true", help="only rewrite the section from the measurements JSON")
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.render:
        data = json.loads(JSON.read_text())
    else:
        data = {
            "command": "python " + " ".join(sys.argv),
            "date": f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
            "machine": machine(),
            "load": ", ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min)",
            "updates": args.updates,
            "rows": [],
        }
    for env_id in [] if args.render else args.families:  # the JSON and the section are rewritten after each
        data["rows"].append(measure(env_id, args.updates))
        print(data["rows"][-1], flush=True)
        JSON.write_text(json.dumps(data, indent=1))
        replace_section(args.notes, section(data, args.env_steps, args.reference))
    text = section(data, args.env_steps, args.reference)
    replace_section(args.notes, text)
    print(text)


if __name__ == "__main__":
    main()
