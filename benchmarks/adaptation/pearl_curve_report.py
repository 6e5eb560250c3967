"""Merge the seeds of ``benchmarks/adaptation/pearl_curve.py`` into a table, a plot and the summary.

    python benchmarks/adaptation/pearl_curve_report.py --env HalfCheetahVel-v0

Reads ``benchmarks/results/table3_runs/<family>_VIBMetaSAC_seed*.json``; writes
``benchmarks/results/pearl_curve_<family>.md`` and ``.png`` and the ``"VIBMetaSAC"`` record of
``summary.json`` (``seeds``, ``meta_train_env_steps``, ``pearl_protocol_return``, ``algorithm2_return``,
``curve`` = [[env_steps, mean PEARL-protocol return], ...]). Curves of different seeds are interpolated on the
union of their evaluation steps (:func:`seed_curves`); the headline is the mean over the seeds that reached 500k
env steps (or, where none has, the longest run's last evaluation) at the last step all of them reached.

A config variant (``pearl_curve.py --meta-kwargs ... --runs-dir benchmarks/results/pearl_curve_runs/<name>``) is
reported apart, beside the default config's seeds at the same env steps, and leaves summary.json alone::

    python benchmarks/adaptation/pearl_curve_report.py --runs-dir benchmarks/results/pearl_curve_runs/lr1e-3

writes ``benchmarks/results/pearl_curve_<family>_<name>.md`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import common
from meta_configs import TEST_TASKS
from pearl_logs import DEFAULT_OUT, PEARL_TASKS, anchors
from summary import update_summary
from table3_analysis import COMPARED_AT, full_seeds, value_at

from sb3_vib.plotting import curve_figure, plot_band, save_curve_figure

RESULTS = common.RESULTS
DEFAULT_RUNS = RESULTS / "table3_runs"  # the default config's seeds, which Table 3 also reads
PEARL_LOGS = DEFAULT_OUT  # PEARL's own returns at 500k and 1M env steps, as pearl_logs.py writes them
STEP_MATCH = 0.005  # evaluations of different seeds this close in env steps are one row of the table
TARGETS = {"HalfCheetahVel-v0": (500_000, -45.0), "Walker2dParams-v0": (1_000_000, 600.0)}
TARGET_SEEDS = 3


def load_runs(env_id: str, runs_dir: Path = DEFAULT_RUNS) -> list[dict[str, Any]]:
    family = env_id.split("-v")[0]
    paths = sorted(runs_dir.glob(f"{family}_VIBMetaSAC_seed*.json"))
    return [r for r in (json.loads(p.read_text()) for p in paths) if r["env_id"] == env_id and r["curve"]]


def seed_curves(runs: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """The union of the seeds' evaluation steps and each seed's ``key`` interpolated there (linearly in log steps,
    as table3_analysis merges seeds), NaN past its last evaluation (a run cut by its time budget or given fewer env
    steps): (steps, values[seed, step]). Steps within ``STEP_MATCH`` of a later one are that one's row, so that
    seeds whose meta-tests land a few env steps apart (500,001 and 500,002) share it."""
    union = np.unique(np.concatenate([[p["env_steps"] for p in r["curve"]] for r in runs]))
    steps = union[np.append(union[1:] > union[:-1] * (1 + STEP_MATCH), True)]
    values = []
    for r in runs:
        own = np.array([p["env_steps"] for p in r["curve"]], float)
        row = np.interp(np.log(steps), np.log(own), [p[key] for p in r["curve"]])
        row[steps > own[-1] * (1 + STEP_MATCH)] = np.nan
        values.append(row)
    return steps, np.array(values)


def headline(steps: np.ndarray, values: np.ndarray) -> tuple[int, int, float]:
    """(seeds, env steps, mean return) at the last step that every seed reached."""
    complete = ~np.isnan(values).any(axis=0)
    last = int(np.flatnonzero(complete)[-1])
    return values.shape[0], int(steps[last]), float(values[:, last].mean())


def mean_at(steps: np.ndarray, values: np.ndarray, at: int) -> float | None:
    """The mean over seeds at ``at`` env steps, interpolated linearly in log steps between evaluations; None when
    some seed has not reached it (``values`` is NaN past a seed's last evaluation)."""
    mean = values.mean(axis=0)  # NaN wherever a seed is missing
    known = ~np.isnan(mean)
    return value_at(steps[known], mean[known], at)


def against_pearl(
    env_id: str, runs: list[dict[str, Any]], steps: np.ndarray, pearl: np.ndarray
) -> dict[str, Any] | None:
    """VIBMetaSAC's PEARL-protocol return beside PEARL's own (its published logs' seed mean, ``PEARL_LOGS``) at
    each step those give, and at VIBMetaSAC's last step (the last evaluation all its seeds share); None for a family
    without a PEARL task. Its seeds are the headline's (``table3_analysis.full_seeds``), so that a seed still short
    of 500k does not cut the comparison at its last step."""
    pearl_at = dict(anchors(env_id, PEARL_LOGS))
    if not pearl_at:
        return None
    pearl = pearl[full_seeds(runs)]
    n_seeds, last_step, last_return = headline(steps, pearl)
    rows = []
    for at in sorted({*pearl_at, COMPARED_AT}):  # the 500k, and every anchor
        theirs = pearl_at.get(at)
        ours = mean_at(steps, pearl, at)
        gap = None if ours is None or theirs is None else ours - theirs
        rows.append({"env_steps": at, "pearl": theirs, "ours": ours, "gap": gap})
    return {
        "pearl_task": PEARL_TASKS[env_id],
        "pearl_source": f"{PEARL_LOGS.name} (PEARL's published training logs, seed mean)",
        "seeds": n_seeds,
        "at_anchors": rows,
        "last": {"env_steps": last_step, "ours": last_return},
    }


def against_pearl_lines(record: dict[str, Any]) -> list[str]:
    """The markdown of :func:`against_pearl`."""
    lines = [
        f"Against PEARL ({record['pearl_task']}: the seed mean of PEARL's published training logs, "
        f"`pearl_logs.json`; VIBMetaSAC: mean of {record['seeds']} seed(s); both PEARL's protocol):",
        "",
        "| env steps | PEARL | VIBMetaSAC | gap (ours - PEARL) |",
        "|---:|---:|---:|---:|",
    ]
    for row in record["at_anchors"]:
        ours = "not reached yet" if row["ours"] is None else f"{row['ours']:.1f}"
        gap = "—" if row["gap"] is None else f"{row['gap']:+.1f}"
        theirs = "—" if row["pearl"] is None else row["pearl"]
        lines.append(f"| {row['env_steps']:,} | {theirs} | {ours} | {gap} |")
    last = record["last"]
    lines.append(f"| {last['env_steps']:,} (VIBMetaSAC's last) | — | {last['ours']:.1f} | — |")
    return lines


def final_check(run: dict[str, Any]) -> tuple[float, float, float, bool]:
    """PEARL's episode 3 vs the return after one posterior episode (Algorithm 2's episode 2), last evaluation:
    (pearl, algorithm2 episode 2, its 95% CI, pearl >= episode 2 - CI)."""
    point = run["curve"][-1]
    pearl, second, ci = point["return"], point["algorithm2_curve"][1], point["algorithm2_curve_ci95"][1]
    return pearl, second, ci, pearl >= second - ci


def plot(env_id: str, steps: np.ndarray, curves: dict[str, np.ndarray], path: Path) -> None:
    fig, ax = curve_figure()
    for (label, values), color in zip(curves.items(), ("tab:blue", "tab:orange"), strict=False):
        mean, std = np.nanmean(values, axis=0), np.nanstd(values, axis=0)
        plot_band(ax, steps, mean, std, color, f"{label} (mean of up to {len(values)} seeds)", marker="o", markersize=3)
    pearl_points = anchors(env_id, PEARL_LOGS)
    if pearl_points:
        ax.scatter(*zip(*pearl_points, strict=True), color="black", marker="*", s=80, label="PEARL (published logs)")
    if env_id in TARGETS:
        ax.axhline(TARGETS[env_id][1], color="gray", linestyle=":", label=f"target {TARGETS[env_id][1]}")
    save_curve_figure(fig, ax, path, f"VIBMetaSAC on {env_id} (mean ± 1 std over seeds)", "return on the test tasks")


def run_commands(run: dict[str, Any]) -> str:
    """The run's command, commit and date; a run resumed in later segments (``pearl_curve.py --resume``) lists
    theirs after it."""
    segments = run.get("segments", [{}])[1:]
    return " then ".join(f"`{s['command']}` (commit {s['commit']}, {s['date']})" for s in [run, *segments])


def markdown(
    env_id: str, runs: list[dict[str, Any]], steps: np.ndarray, pearl: np.ndarray, a2: np.ndarray, variant: str = ""
) -> str:
    cfg = {**runs[0]["config"], **runs[0]["config"].get("policy_kwargs", {})}
    source = "PEARL's preset" if cfg.get("config_name") == "pearl" else "benchmarks/adaptation/meta_configs.py's"

    def value(key: str) -> Any:  # a key the config leaves to VIBMetaSAC's default (the PEARL preset does)
        return cfg.get(key, "default")

    lines = [
        f"# VIBMetaSAC on {env_id}{f' (variant {variant})' if variant else ''}: meta-training curve, PEARL's "
        "protocol beside Algorithm 2",
        "",
        "Commands: " + "; ".join(map(run_commands, runs)),
        "",
        "Machines: "
        + "; ".join(f"seed {r['seed']}: {r['machine']}" for r in runs)
        + ". Runs side by side, one core each, sharing the 2 cores with other jobs.",
        "",
        f"Config ({source} for {env_id}): nets {value('net_arch')}, encoder "
        f"{value('encoder_net_arch')}, meta-batch {cfg['meta_batch_size']} x batch {value('batch_size')}, "
        f"{cfg['gradient_steps']} updates per iteration of {cfg['tasks_per_iteration']} tasks x "
        f"({cfg['prior_steps']} prior + {cfg.get('posterior_context_steps', 0)} posterior-context + "
        f"{cfg['posterior_steps']} posterior steps), initial {cfg['initial_steps_per_task']} steps per train task, "
        f"lr {value('learning_rate')}; device {cfg.get('device', 'cpu')}.",  # runs before --device: the CPU
        "",
        f"Protocols, on the {cfg['n_test_tasks']} test tasks ({TEST_TASKS.get(env_id, 'held out')}), 3 episodes "
        "each: **PEARL** = "
        "episode 3 after 2 exploration episodes on the prior (PEARL's AverageReturn_all_test_tasks); "
        "**Algorithm 2** = episode 3, z re-inferred after every episode.",
        "",
        "| env steps | seeds | PEARL protocol (mean ± std) | Algorithm 2 (mean ± std) | per seed (PEARL) |",
        "|---:|---:|---:|---:|---|",
    ]
    for i, step in enumerate(steps):
        here = ~np.isnan(pearl[:, i])
        per_seed = ", ".join("—" if np.isnan(v) else f"{v:.1f}" for v in pearl[:, i])
        lines.append(
            f"| {step} | {here.sum()} | {pearl[here, i].mean():.1f} ± {pearl[here, i].std():.1f} | "
            f"{a2[here, i].mean():.1f} ± {a2[here, i].std():.1f} | {per_seed} |"
        )
    lines += ["", "Per seed, at its last evaluation:", ""]
    lines += ["| seed | env steps | updates | complete | PEARL ep. 3 | Algorithm 2 ep. 2 (±95% CI) | no fall |"]
    lines += ["|---:|---:|---:|---|---:|---:|---|"]
    for r in runs:
        p, second, ci, ok = final_check(r)
        last = r["curve"][-1]
        lines.append(
            f"| {r['seed']} | {last['env_steps']} | {last['updates']} | {r['complete']} | {p:.1f} | "
            f"{second:.1f} ± {ci:.1f} | {'yes' if ok else 'NO'} |"
        )
    comparison_to_pearl = against_pearl(env_id, runs, steps, pearl)
    if comparison_to_pearl is not None:
        lines += ["", *against_pearl_lines(comparison_to_pearl)]
    if env_id in TARGETS:
        at, target = TARGETS[env_id]
        n_all = ~np.isnan(pearl).any(axis=0)
        reached = [s for s, v, ok in zip(steps, np.nanmean(pearl, axis=0), n_all, strict=True) if ok and v >= target]
        reached = [s for s in reached if s <= at]
        verdict = f"reached at {reached[0]} env steps" if reached else "not reached by the mean of all seeds"
        done = sum(r["curve"][-1]["env_steps"] >= at for r in runs)  # seeds that ran to the target's env steps
        if done < TARGET_SEEDS:  # a mean over fewer seeds does not judge it
            verdict = f"not judged yet ({done} of {TARGET_SEEDS} seeds at {at}; the mean so far: {verdict})"
        lines += [
            "",
            f"Target: mean over {TARGET_SEEDS} seeds >= {target} at <= {at:,} env steps with PEARL's "
            f"protocol: {verdict} "
            f"({len(runs)} seed(s), {sum(r['complete'] for r in runs)} of them run to the full budget). PEARL's "
            "published logs: " + ", ".join(f"{v} at {s:,}" for s, v in anchors(env_id, PEARL_LOGS)),
        ]
    return "\n".join(lines) + "\n"


def config_difference(runs: list[dict[str, Any]], base_runs: list[dict[str, Any]]) -> str:
    """What the variant's config changes in the default's: "key default -> variant", ..., over the keys both
    records hold (later runs record more keys, e.g. ``device``, whose absence meant the value they record)."""
    cfg, base = runs[0]["config"], base_runs[0]["config"]
    keys = sorted(k for k in cfg.keys() & base.keys() if cfg[k] != base[k])
    return ", ".join(f"{k} {base[k]} -> {cfg[k]}" for k in keys) or "nothing"


def comparison(runs: list[dict[str, Any]], base_runs: list[dict[str, Any]]) -> list[str]:
    """The variant's PEARL-protocol return beside the default config's, at the evaluation steps both have: all
    the default's seeds, and the default's seeds that the variant also ran (the paired difference)."""
    steps, pearl = seed_curves(runs, "return")
    base_steps, base = seed_curves(base_runs, "return")
    by_seed = {r["seed"]: i for i, r in enumerate(runs)}
    paired = [j for j, r in enumerate(base_runs) if r["seed"] in by_seed]  # the default's runs of shared seeds
    order = [by_seed[base_runs[j]["seed"]] for j in paired]  # the variant's runs of those seeds
    seeds = [base_runs[j]["seed"] for j in paired]
    lines = [
        f"Variant against the default config (`{DEFAULT_RUNS.relative_to(RESULTS.parent.parent)}`), PEARL protocol: "
        f"{config_difference(runs, base_runs)}.",
        "",
        "| env steps | variant (mean ± std, seeds) | default, all seeds | default, same seeds | variant - default, "
        "same seeds (mean, per seed) |",
        "|---:|---:|---:|---:|---|",
    ]
    for i, step in enumerate(steps):
        if step not in base_steps:
            continue
        j = int(np.flatnonzero(base_steps == step)[0])
        here, base_here = pearl[:, i][~np.isnan(pearl[:, i])], base[:, j][~np.isnan(base[:, j])]
        diff = pearl[order, i] - base[paired, j]
        shared = ~np.isnan(diff)
        per_seed = ", ".join(f"seed {s} {d:+.1f}" for s, d, ok in zip(seeds, diff, shared, strict=True) if ok)
        lines.append(
            f"| {step} | {here.mean():.1f} ± {here.std():.1f} ({len(here)}) | {base_here.mean():.1f} ± "
            f"{base_here.std():.1f} ({len(base_here)}) | {base[paired, j][shared].mean():.1f} | "
            f"{diff[shared].mean():+.1f} ({per_seed}) |"
        )
    return lines


def report_paths(env_id: str, variant: str = "") -> tuple[Path, Path]:
    """(markdown, plot) of a family's report, or of a config variant's (whose folder name may hold a "." as in
    ``w2v_lr3e-4_u0.4``: the suffix is appended, not substituted)."""
    name = f"pearl_curve_{env_id.split('-v')[0]}{'_' + variant if variant else ''}"
    return RESULTS / f"{name}.md", RESULTS / f"{name}.png"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HalfCheetahVel-v0")
    parser.add_argument("--runs-dir", type=Path, default=DEFAULT_RUNS, help="a variant's runs (see above)")
    args = parser.parse_args()
    runs = load_runs(args.env, args.runs_dir)
    if not runs:
        raise SystemExit(f"no pearl_curve.py runs for {args.env} in {args.runs_dir}")
    steps, pearl = seed_curves(runs, "return")
    _, a2 = seed_curves(runs, "algorithm2_return")
    variant = args.runs_dir.name if args.runs_dir.resolve() != DEFAULT_RUNS else ""
    md, png = report_paths(args.env, variant)
    plot(args.env, steps, {"PEARL protocol": pearl, "Algorithm 2": a2}, png)
    text = markdown(args.env, runs, steps, pearl, a2, variant)
    base_runs = load_runs(args.env) if variant else []
    if base_runs:
        text += "\n" + "\n".join(comparison(runs, base_runs)) + "\n"
    md.write_text(text)
    print(text)
    if variant:  # the headline (summary.json) is the default config's
        return
    full = full_seeds(runs)
    n_seeds, at, pearl_return = headline(steps, pearl[full])
    record = {
        "seeds": n_seeds,
        "meta_train_env_steps": at,
        "pearl_protocol_return": pearl_return,
        "algorithm2_return": headline(steps, a2[full])[2],
        "curve": [[int(s), float(v)] for s, v in zip(steps, np.nanmean(pearl[full], axis=0), strict=True)],
        "against_pearl": against_pearl(args.env, runs, steps, pearl),
        "partial_seeds": [
            {
                "seed": r["seed"],
                "env_steps": r["curve"][-1]["env_steps"],
                "pearl_protocol_return": r["curve"][-1]["return"],
            }
            for i, r in enumerate(runs)
            if i not in full
        ],
    }
    update_summary(args.env, {"VIBMetaSAC": record})


if __name__ == "__main__":
    main()
