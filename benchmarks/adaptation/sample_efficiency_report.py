"""The markdown table and PNGs of benchmarks/adaptation/sample_efficiency.py, from its JSON state (partial or complete).

python benchmarks/adaptation/sample_efficiency_report.py benchmarks/results/sample_efficiency_PointGoal.json
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_vib.evaluation import AdaptationResult, ci95
from sb3_vib.plotting import plot_adaptation_summary, plot_learning_curves

PROTOCOLS = {
    "episode": "Algorithm 2: z ~ posterior, re-inferred after every episode",
    "pearl": "PEARL's protocol: 2 exploration episodes on the prior, then z ~ posterior",
    "first": "z ~ prior in episode 1, then the posterior mean after every episode",
    "step": "z ~ posterior, re-inferred after every step",
    "step_first": "z re-inferred after every step: sampled from it in episode 1, its mean afterwards",
}


def _score(state: dict[str, Any], value: float) -> float:
    ref = state.get("references")
    if not ref:
        return float("nan")
    return (value - ref["low"]) / (ref["high"] - ref["low"])


def velocity_references(env_id: str, n_train: int, horizon: int) -> dict[str, Any]:
    """Analytic bounds of a target-velocity family's returns (reward -|v - v*| - control cost), used as its
    score scale because a CPU-budget oracle SAC is no ceiling (it scored below VIBMetaSAC). Score 1: zero
    velocity error and zero control cost at every step (return 0, which no policy exceeds); score 0: the best
    task-agnostic runner, also idealised: the median train target held from the first step with no control cost
    (-E|v* - median| x horizon on the test tasks), an upper bound of what any policy that ignores the task gets."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_vib.common.vec_env import MultiTaskVecEnv

    env = MultiTaskVecEnv(make_vec_env(env_id), n_train, None, 0)
    velocities = np.array([t["velocity"] for t in env.tasks])
    train, test = velocities[:n_train], velocities[n_train:]
    env.close()
    median = float(np.median(train))
    return {
        "high": 0.0,
        "high_desc": "perfect tracking with no control cost (return 0: an upper bound, not a policy)",
        "low": float(-np.abs(test - median).mean() * horizon),
        "low_desc": f"an ideal constant-speed runner at the median train target {median:.2f} (no control cost)",
    }


def _fmt(value: float, digits: int = 2) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _results(state: dict[str, Any], protocol: str) -> dict[str, AdaptationResult]:
    return {s: AdaptationResult.from_dict(v[protocol]) for s, v in state["vib"].items() if protocol in v}


def _pooled(results: dict[str, AdaptationResult]) -> tuple[np.ndarray, np.ndarray]:
    """Mean per episode over seeds and tasks, and the 95% CI over seeds (over tasks with one seed)."""
    if len(results) > 1:
        per_seed = np.stack([r.curve for r in results.values()])
        return per_seed.mean(axis=0), ci95(per_seed, axis=0)
    (only,) = results.values()
    return only.curve, only.curve_ci95


def _match_steps(curve: list[list[float]], threshold: float) -> tuple[float, bool, float]:
    """First evaluated step at which SAC's return reaches ``threshold`` (else its last step, a lower bound), and
    the evaluation before it (the crossing lies in between)."""
    previous = 0.0
    for steps, ret in curve:
        if ret >= threshold:
            return float(steps), True, previous
        previous = float(steps)
    return (float(curve[-1][0]) if curve else float("nan")), False, previous


def _lr(state: dict[str, Any], run: dict[str, Any]) -> float:
    return float(run.get("learning_rate", state["config"].get("sac_learning_rate", float("nan"))))


def sac_learning_rates(state: dict[str, Any]) -> list[float]:
    """The SAC-from-scratch variants (learning rates) present, the run's own config first."""
    own = state["config"].get("sac_learning_rate")
    return sorted({_lr(state, r) for r in state["sac"]}, key=lambda lr: (lr != own, lr))


def efficiency_rows(
    state: dict[str, Any], protocol: str, k: int, lr: float | None = None, pooled: bool = False
) -> list[dict[str, Any]]:
    """Per (seed, SAC task): VIBMetaSAC's return on that task after ``k`` episodes of context, SAC's steps to
    match it and the ratio to the ``k * horizon`` steps VIBMetaSAC spent. ``pooled``: the target is the seed's
    mean return over all held-out tasks instead (no luck from which tasks SAC ran on)."""
    rows = []
    for seed, res in _results(state, protocol).items():
        index = {int(t): i for i, t in enumerate(res.task_ids)}
        for run in state["sac"]:
            if run["task_id"] not in index or not run["curve"] or (lr is not None and _lr(state, run) != lr):
                continue
            target = float(res.returns[:, k].mean() if pooled else res.returns[index[run["task_id"]], k])
            vib_steps = float(res.episode_lengths[index[run["task_id"]], :k].sum())
            steps, matched, before = _match_steps(run["curve"], target)
            rows.append(
                dict(
                    seed=seed,
                    task_id=run["task_id"],
                    target=target,
                    vib_steps=vib_steps,
                    sac_steps=steps,
                    matched=matched,
                    before=before,
                    ratio=steps / vib_steps,
                    lr=_lr(state, run),
                )
            )
    return rows


def _ratio_summary(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return "n/a"
    ratios = np.array([r["ratio"] for r in rows])
    bounds = sum(not r["matched"] for r in rows)
    text = f"median {np.median(ratios):.0f}x (min {ratios.min():.0f}x, max {ratios.max():.0f}x, n={len(rows)})"
    return text + (f"; {bounds} of {len(rows)} are lower bounds (SAC never matched)" if bounds else "")


def _best(state: dict[str, Any], run: dict[str, Any]) -> str:
    best = max(c[1] for c in run["curve"])
    return f"{_fmt(best)} ({_fmt(_score(state, best))})"


def markdown(state: dict[str, Any]) -> str:
    env, horizon = state["env"], state["horizon"]
    ref = state.get("references") or {}
    out = [f"# Sample efficiency on new tasks: {env}", ""]
    if state["status"] in ("running", "partial"):  # interrupted; "time budget reached" ran every phase, shorter
        out += [f"**Partial result** (status: {state['status']}, {state.get('elapsed_s', 0):.0f} s elapsed).", ""]
    out += [
        f"Command: `{state['command']}`",
        "",
        f"- Date: {state['date']}; machine: {state['machine']}",
        f"- Seeds: {state['seeds']}; horizon {horizon}; {state['n_train_tasks']} train tasks, every held-out task "
        "in the meta-test; every meta-test action deterministic, z sampled once per episode (PEARL)",
        f"- VIBMetaSAC kwargs: `{json.dumps(state['meta_kwargs'])}`",
        f"- Budgets: `{json.dumps(state['config'])}`",
    ]
    for budgets in state.get("baseline_budgets", []):
        out.append(f"- Baseline budgets (merged run): `{json.dumps(budgets)}`")
    if state.get("reused_baselines_from"):
        out.append(f"- SAC and oracle runs reused from `{state['reused_baselines_from']}`")
    if ref:
        out.append(
            f"- Score 0 = {_fmt(ref['low'])} ({ref['low_desc']}); score 1 = {_fmt(ref['high'])} "
            f"({ref['high_desc']})"
            + (f"; heading for the mean goal gives {_fmt(ref['mean_goal'])}" if "mean_goal" in ref else "")
        )
    out += [
        "",
        "## Meta-training",
        "",
        "| seed | env steps | updates | wall time (s) | stopped by time budget |",
        "|---:|---:|---:|---:|---|",
    ]
    for seed, v in state["vib"].items():
        t = v["train"]
        out.append(f"| {seed} | {t['env_steps']} | {t['updates']} | {t['wall_s']:.0f} | {t['stopped_early']} |")

    out += [
        "",
        "## Adaptation on the held-out tasks (no gradient step)",
        "",
        "Mean return over seeds and tasks, ±95% CI over seeds (over tasks with one seed); score in brackets.",
        "",
    ]
    episodes = 0
    for protocol, label in PROTOCOLS.items():
        results = _results(state, protocol)
        if not results:
            continue
        mean, ci = _pooled(results)
        episodes = len(mean)
        if protocol == "episode":
            out += [
                "| protocol | "
                + " | ".join(
                    "episode 1 (prior)" if k == 0 else f"after {k} episode{'s' * (k > 1)} ({k * horizon} steps)"
                    for k in range(episodes)
                )
                + " |",
                "|---|" + "---:|" * episodes,
            ]
        out.append(
            f"| {label} | "
            + " | ".join(f"{_fmt(m)} ±{_fmt(c)} ({_fmt(_score(state, m))})" for m, c in zip(mean, ci, strict=True))
            + " |"
        )
    for key, label in (("no_inference", "no inference, z ~ prior"), ("no_inference_mean", "no inference, z = 0")):
        results = _results(state, key)
        if results:
            value = float(np.mean([r.returns.mean() for r in results.values()]))
            out.append(
                f"| {label} (every episode) | "
                + " | ".join([f"{_fmt(value)} ({_fmt(_score(state, value))})"] * max(episodes, 1))
                + " |"
            )
    if state.get("oracle"):
        o = state["oracle"]
        out.append(
            f"| oracle SAC, task observed ({o['env_steps']} steps) | "
            + " | ".join([f"{_fmt(o['mean'])} ({_fmt(_score(state, o['mean']))})"] * max(episodes, 1))
            + " |"
        )
    for seed, res in _results(state, "episode").items():
        out += [
            "",
            f"<details><summary>seed {seed}: every (task, episode) return</summary>",
            "",
            res.task_table(),
            "",
            "</details>",
        ]

    out += ["", "## Sample efficiency: SAC from scratch vs VIBMetaSAC", ""]
    if state["sac"]:
        out += [
            "SAC (same nets and gamma, task not observed) evaluated at log-spaced env steps; 'steps to match' is "
            "the first evaluation at which it reaches VIBMetaSAC's return on the same task after k episodes of "
            "context; the ratio divides it by the k x horizon steps VIBMetaSAC spent on the task.",
            "",
        ]
        for protocol, label in PROTOCOLS.items():
            if not _results(state, protocol):
                continue
            out += [
                f"<details><summary>per seed and task: {label}</summary>",
                "",
                "| seed | task | SAC lr | k | VIBMetaSAC return (score) | SAC steps to match (previous evaluation) "
                "| ratio |",
                "|---:|---:|---:|---:|---:|---:|---:|",
            ]
            for k in range(1, episodes):
                for r in efficiency_rows(state, protocol, k):
                    steps = f"{r['sac_steps']:.0f} ({r['before']:.0f})" if r["matched"] else f"> {r['sac_steps']:.0f}"
                    ratio = f"{r['ratio']:.0f}x" if r["matched"] else f"> {r['ratio']:.0f}x"
                    out.append(
                        f"| {r['seed']} | {r['task_id']} | {r['lr']:g} | {k} | {_fmt(r['target'])} "
                        f"({_fmt(_score(state, r['target']))}) | {steps} | {ratio} |"
                    )
            out += ["", "</details>", ""]
        out += [
            "Summary over seeds and SAC tasks; 'per task' matches VIBMetaSAC's return on the task SAC learns, "
            "'mean' matches VIBMetaSAC's mean over all held-out tasks (independent of which tasks SAC ran on).",
            "",
            "| protocol | k | SAC lr | ratio, per task | ratio, mean over held-out tasks |",
            "|---|---:|---:|---|---|",
        ]
        for protocol, label in PROTOCOLS.items():
            if not _results(state, protocol):
                continue  # a protocol these runs did not meta-test with
            for k in range(1, episodes):
                for lr in sac_learning_rates(state):
                    per_task = _ratio_summary(efficiency_rows(state, protocol, k, lr))
                    mean = _ratio_summary(efficiency_rows(state, protocol, k, lr, pooled=True))
                    out.append(f"| {label} | {k} | {lr:g} | {per_task} | {mean} |")
        out += [
            "",
            "SAC from scratch, best return reached: "
            + "; ".join(
                f"task {r['task_id']} (lr {_lr(state, r):g}): {_best(state, r)} in {r['env_steps']} steps, "
                f"{r['wall_s']:.0f} s"
                for r in state["sac"]
                if r["curve"]
            ),
        ]
    else:
        out.append("(not run yet)")
    out += [
        "",
        "## Targets",
        "",
        *targets(state),
        "",
        f"Plots: `{state.get('stem', '')}_adaptation.png`, `{state.get('stem', '')}_from_scratch.png`.",
    ]
    if state.get("notes"):
        out += ["", "## Notes", "", state["notes"]]
    return "\n".join(out) + "\n"


def targets(state: dict[str, Any]) -> list[str]:
    """Each target, per protocol: met or not, with the numbers."""
    lines = []
    no_inf = _results(state, "no_inference")
    no_inf_value = float(np.mean([r.returns.mean() for r in no_inf.values()])) if no_inf else float("nan")
    for protocol, label in PROTOCOLS.items():
        results = _results(state, protocol)
        if not results:
            continue
        mean, ci = _pooled(results)
        k_max = min(2, len(mean) - 1)
        best_k = max(range(1, k_max + 1), key=lambda k: mean[k])
        if state["env"].startswith("PointGoal"):
            score = _score(state, mean[best_k])
            verdict = "met" if score >= 0.8 else "NOT met"
            lines.append(f"- {label}: score after {best_k} episode(s) of context {_fmt(score)} (>= 0.8: {verdict})")
        else:
            above = mean[-1] - ci[-1] > no_inf_value
            lines.append(
                f"- {label}: adapted return {_fmt(mean[-1])} ±{_fmt(ci[-1])} vs no inference {_fmt(no_inf_value)} "
                f"(clearly above: {'met' if above else 'NOT met'})"
            )
        if not state["sac"]:
            lines[-1] += "; ratio: SAC baselines not run yet"
        for lr in sac_learning_rates(state):
            for k in range(1, k_max + 1):
                rows = efficiency_rows(state, protocol, k, lr, pooled=True)
                ratio = float(np.median([r["ratio"] for r in rows]))
                bound = sum(not r["matched"] for r in rows)
                lines[-1] += (
                    f"; median ratio (mean target) at k = {k} vs SAC lr {lr:g}: {_fmt(ratio, 0)}x"
                    + (f" ({bound} of {len(rows)} lower bounds)" if bound else "")
                    + f" (>= 200x: {'met' if ratio >= 200 else ('NOT met' if not bound else 'NOT shown')})"
                )
    return lines or ["(no meta-test yet)"]


def write(state: dict[str, Any], stem: Path) -> None:
    state["stem"] = stem.name
    stem.with_suffix(".md").write_text(markdown(state))
    ref = state.get("references") or {}
    lines = {}
    if ref:
        lines[f"oracle ({ref['high_desc']})"] = ref["high"]
        lines[f"task-agnostic ({ref['low_desc']})"] = ref["low"]
    if state.get("oracle") and not ref.get("high_desc", "").startswith("oracle SAC"):
        lines["oracle SAC (task observed)"] = state["oracle"]["mean"]
    no_inf = _results(state, "no_inference")
    if no_inf:
        lines["no inference (z ~ prior)"] = float(np.mean([r.returns.mean() for r in no_inf.values()]))
    curves = {label: _pooled(_results(state, p)) for p, label in PROTOCOLS.items() if _results(state, p)}
    if curves:
        plot_adaptation_summary(
            curves,
            stem.parent / f"{stem.name}_adaptation.png",
            lines,
            f"VIBMetaSAC on held-out {state['env']} tasks (seeds {state['seeds']})",
        )
    if state["sac"]:
        rates = sac_learning_rates(state)
        several = len(rates) > 1
        label = lambda r: f"SAC, task {r['task_id']}" + (f", lr {_lr(state, r):g}" if several else "")  # noqa: E731
        done = [r for r in state["sac"] if r["curve"]]
        runs = {label(r): (np.array([c[0] for c in r["curve"]]), np.array([c[1] for c in r["curve"]])) for r in done}
        task_ids = sorted({r["task_id"] for r in done})
        style = lambda r: ("-", "--", ":")[rates.index(_lr(state, r)) % 3]  # noqa: E731
        styles = {label(r): (task_ids.index(r["task_id"]), style(r)) for r in done}
        sac_lines = {}
        if curves:
            mean, _ = curves[PROTOCOLS["episode"]]
            for k in range(1, len(mean)):
                sac_lines[f"VIBMetaSAC after {k} episode(s) = {k * state['horizon']} steps"] = float(mean[k])
        sac_lines.update({k: v for k, v in lines.items() if not k.startswith("task-agnostic")})
        plot_learning_curves(
            runs,
            stem.parent / f"{stem.name}_from_scratch.png",
            sac_lines,
            f"SAC from scratch on held-out {state['env']} tasks",
            styles,
        )


def merge(paths: list[Path], baselines: list[Path] | None) -> dict[str, Any]:
    """One state from runs of single seeds (run side by side) and, optionally, a baselines-only run."""
    states = [json.loads(p.read_text()) for p in paths]
    state = copy.deepcopy(states[0])
    for other in states[1:]:
        state["vib"].update(other["vib"])
    state["seeds"] = sorted(int(s) for s in state["vib"])
    for path_state in states[1:]:
        state["sac"] += path_state["sac"]
    state["command"] = "` and `".join(s["command"] for s in states)
    state["status"] = "partial" if any(s["status"] in ("running", "partial") for s in states) else "complete"
    for path in baselines or []:  # SAC runs are concatenated, the last oracle (and its references) wins
        base = json.loads(path.read_text())
        state["sac"] = [*state["sac"], *base["sac"]]
        if base["oracle"]:
            state["oracle"] = base["oracle"]
            state["references"] = base["references"] or state.get("references")
        state["command"] += f"` and `{base['command']}"
        budgets = {k: v for k, v in base["config"].items() if k.startswith(("sac", "oracle", "eval"))}
        state.setdefault("baseline_budgets", []).append(budgets)
    if state["env"].startswith("HalfCheetahVel"):
        state["references"] = velocity_references(state["env"], state["n_train_tasks"], state["horizon"])
    longest: dict[tuple[int, float], dict[str, Any]] = {}  # of several runs on one (task, lr), the longest
    for run in state["sac"]:
        key = (run["task_id"], _lr(state, run))
        if key not in longest or run["env_steps"] > longest[key]["env_steps"]:
            longest[key] = run
    state["sac"] = sorted(longest.values(), key=lambda r: (r["task_id"], _lr(state, r)))
    return state


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("json", type=Path, nargs="+", help="result JSON(s) of sample_efficiency.py")
    parser.add_argument("--baselines", type=Path, nargs="*", help="--only baselines results to merge in")
    parser.add_argument("--out", type=Path, help="stem of the merged result (default: the first JSON's)")
    parser.add_argument("--notes", type=Path, help="a markdown file appended as the Notes section")
    args = parser.parse_args()
    merged = merge(args.json, args.baselines)
    if args.notes is not None:
        merged["notes"] = args.notes.read_text()
    out = args.out or args.json[0].with_suffix("")
    out.with_suffix(".json").write_text(json.dumps(merged, indent=1, default=float))
    write(merged, out)
