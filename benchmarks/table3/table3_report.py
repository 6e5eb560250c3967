"""Merge the Table 3 runs, compute the paper's Section 4.2 ratio, write table3.md, one figure per family, summary.json.

    python benchmarks/table3/table3_report.py [--runs-dir benchmarks/results/table3_runs ...] \
        [--out benchmarks/results] [--notes benchmarks/results/table3_notes.md] [--readme README.md]

Reads every ``<env>_<method>_seed<k>.json`` of the run directories (``benchmarks/table3/table3.py`` writes
MAML-TRPO, ProMP and RL2 runs; VIBMetaSAC's come from ``benchmarks/adaptation/pearl_curve.py`` in the same shape) and
works with any subset of them. ``--readme`` also writes the compact table of the README's "Reproducing the paper"
section and the paragraph under it (the ratios by kind, each beside the paper's value, and those that differ on
VIBMetaSAC's Algorithm 2 curve), between its two marker lines (``README_BEGIN``, ``README_END``), so the README's
figures are the report's (the README table and how each cell is worded: ``table3_readme.py``).

The definitions (how a curve, an asymptote, a trend and the ratio are read) are those of
``benchmarks/table3/table3_analysis.py``, written into table3.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import common
import table3_analysis
from summary import update_summary
from table3_analysis import BASELINES, COMPARED_AT, OURS, curve_arrays, family_results, load_runs, value_at
from table3_readme import (
    FELL,
    NO_RUN,
    PAPER_RATIO,
    TREND_CELL,
    families_with_runs,
    family_order,
    fmt,
    paper_cell,
    ratio_cell,
    ratio_value,
    readme_parts,
    readme_table,
    short,
)

from sb3_vib.plotting import curve_figure, curve_panels, plot_band, save_curve_figure, save_panels

RESULTS = common.RESULTS
# the paper's Figures 3-5: which families each one shows, as panels (a) and (b)
PAPER_FIGURES = {
    "figure3": ("Walker2dVel-v0", "HalfCheetahVel-v0"),
    "figure4": ("AntFwdBack-v0", "HumanoidDir-v0"),
    "figure5": ("Walker2dParams-v0", "AntParams-v0"),
}
METHOD_COLORS = {"VIBMetaSAC": "tab:red", "MAML-TRPO": "tab:blue", "ProMP": "tab:green", "RL2": "tab:purple"}


def merge_summary(path: Path, env_id: str, family: dict[str, Any]) -> None:
    """Update only this script's keys of ``env_id`` in ``summary.json``: the baselines' records and the ratios, or
    per baseline the reason there is none (``times_vs_<method>_none``). A baseline with no run in the run
    directories loses its record there (the runs are the record)."""
    keys = (
        "seeds",
        "meta_train_env_steps",
        "asymptotic_return",
        "steps_to_asymptote",
        "plateaued",
        "trend",
        "learned",
        "curve",
    )
    entries: dict[str, Any] = {}
    for method in BASELINES:
        if method in family["methods"]:
            entries[method] = {k: family["methods"][method][k] for k in keys}
            # the summary's curve shape (as VIBMetaSAC's): [[env_steps, mean return], ...]
            entries[method]["curve"] = [[p["env_steps"], p["return"]] for p in entries[method]["curve"]]
            seeds = entries[method]["seeds"]
            entries[method]["seeds"] = len(seeds) if isinstance(seeds, list) else seeds  # n, as VIBMetaSAC's
    present = [m for m in BASELINES if m in family["methods"]]
    for method in BASELINES:  # the run directories are the record: a baseline without runs has no entry
        if method not in present:
            entries[f"times_vs_{method}_none"] = NO_RUN
    lower = []
    for method in present:
        r = family["ratios"].get(method)
        if r is not None and r["ratio"] is not None and not r["at_first_meta_test"]:  # a learned crossing
            entries[f"times_vs_{method}"] = r["ratio"]
            if r["lower_bound"]:
                lower.append(method)
        else:
            entries[f"times_vs_{method}_none"] = _no_ratio_reason(r)
    if lower:  # the flag, and which ratios it is about where a family mixes exact ratios and bounds
        entries["times_lower_bound"] = True
        entries["times_lower_bound_for"] = lower
    family_keys = ("times_lower_bound", "times_lower_bound_for", "times_at_first_meta_test")
    drop = tuple(k for m in BASELINES for k in (m, f"times_vs_{m}", f"times_vs_{m}_none")) + family_keys
    if entries or drop:
        update_summary(env_id, entries, path, drop)


def _no_ratio_reason(r: dict[str, Any] | None) -> str:
    """Why a family has no ratio against a baseline at a crossing VIBMetaSAC learned (summary.json's
    ``times_vs_<method>_none``)."""
    if r is not None and r["ratio"] is not None:  # at VIBMetaSAC's first meta-test
        return (
            f"VIBMetaSAC's first meta-test ({r['vib_steps']:,} env steps) is already at or above the baseline's "
            f"asymptote: {ratio_value(r)} bounds the ratio from below at its starting level, not a learned crossing"
        )
    return ratio_cell(r)


def draw_family(ax: Any, family: dict[str, Any]) -> None:
    """A family's methods on ``ax``: mean ± 1 std over seeds against env steps (log axis), the Algorithm 2 reading
    dashed, the baselines' asymptotes dotted, each method's seeds in the legend."""
    for method, rec in family["methods"].items():
        (steps, mean), std = curve_arrays(rec["curve"]), curve_arrays(rec["curve"], "std")[1]
        color, seeds = METHOD_COLORS.get(method, "black"), rec["seeds"]
        fell = ", " + FELL if rec["trend"] == "fell" else ""
        names = ", ".join(str(s) for s in seeds)
        plot_band(ax, steps, mean, std, color, f"{method} (seed{'s' * (len(seeds) > 1)} {names}{fell})")
        if "algorithm2_curve" in rec:
            ax.plot(
                *curve_arrays(rec["algorithm2_curve"]),
                color=color,
                linestyle="--",
                linewidth=1.2,
                label=f"{method}, Algorithm 2 reading",
            )
        if "asymptotic_return" in rec and not fell:  # a fallen curve's last points are no asymptote
            ax.axhline(rec["asymptotic_return"], color=color, linestyle=":", linewidth=1.5)
    ax.set_xscale("log")


def plot_family(env_id: str, family: dict[str, Any], path: Path) -> None:
    fig, ax = curve_figure()
    draw_family(ax, family)
    save_curve_figure(
        fig, ax, path, f"{env_id}: mean ± 1 std over seeds, asymptotes dotted", "meta-test return (held-out tasks)"
    )


def plot_paper_figure(name: str, families: dict[str, Any], path: Path) -> None:
    """The paper's ``name`` (figure3, figure4, figure5): its two families side by side as panels (a) and (b)."""
    fig, axes = curve_panels(len(PAPER_FIGURES[name]))
    for ax, letter, env_id in zip(axes, "ab", PAPER_FIGURES[name], strict=False):
        if env_id in families:
            draw_family(ax, families[env_id])
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(f"({letter}) {env_id}")
        ax.set_xlabel("meta-training env steps")
        ax.set_ylabel("meta-test return (held-out tasks)")
    number = name.removeprefix("figure")
    save_panels(fig, path, f"Figure {number}: mean ± 1 std over seeds, asymptotes dotted, Algorithm 2 reading dashed")


def markdown(runs: dict[str, dict[str, list[dict[str, Any]]]], families: dict[str, Any], command: str) -> str:
    lines = [
        "# Table 3: meta-training sample efficiency against MAML-TRPO, ProMP (and RL2)",
        "",
        f"Command: `{command}` (merges every run in the run directories; each run's own command is listed below).",
        "",
        table3_analysis.__doc__.split("Definitions (written into table3.md):", 1)[1].strip(),
        "",
        "| family | method | seeds | meta-train env steps | asymptotic return | steps to asymptote | plateaued "
        "| VIBMetaSAC steps to it | ratio (ours) | Algorithm 2 reading: steps to it, ratio | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id in family_order(set(runs)):
        family = families.get(env_id)
        if family is None:
            lines.append(f"| {env_id} | no runs yet | | | | | | | | | ≈{PAPER_RATIO.get(env_id, '—')} |")
            continue
        for method, rec in family["methods"].items():
            r = family["ratios"].get(method)
            ratio = "" if method == OURS else ratio_cell(r)
            vib_steps = fmt(None if r is None else r["vib_steps"], 0)
            a2 = family["ratios_algorithm2"].get(method)
            algorithm2 = "" if a2 is None else f"{fmt(a2['vib_steps'], 0)}, {ratio_cell(a2)}"
            paper = paper_cell(env_id, method)
            lines.append(
                f"| {env_id} | {method} | {len(rec['seeds'])} | {rec['meta_train_env_steps']:,} | "
                f"{fmt(rec.get('asymptotic_return'))} | {fmt(rec.get('steps_to_asymptote'), 0)} | "
                f"{TREND_CELL[rec['trend']]} | {vib_steps} | "
                f"{ratio} | {algorithm2} | {paper} |"
            )
    lines += [
        "",
        *plateau_table(families),
        "",
        "## Runs",
        "",
        "A run resumed in segments (`table3.py --resume`) lists its segments' totals and its first command, "
        "and each segment's env steps per second of wall time and seconds per iteration (its commit beside).",
        "",
        "| run | complete | segments | budget (min) | iterations (VIBMetaSAC: updates) | env steps | wall (s) "
        "| per segment: env steps/s, s/iteration (commit) | load avg | command | machine | date | commit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id in sorted(runs):
        for method, method_runs in sorted(runs[env_id].items()):
            for r in sorted(method_runs, key=lambda r: r["seed"]):
                t = run_totals(r)
                lines.append(
                    f"| {env_id} {method} seed {r['seed']} | {r.get('complete')} | {t['segments']} | "
                    f"{t['budget_minutes']} | {t['iterations']} | {t['env_steps']:,} | {t['wall_s']} | "
                    f"{segment_rates(r)} | {r.get('load_average_1_5_15_min', '—')} | `{r['command']}` | "
                    f"{r['machine']} | {r['date']} | {r['commit'][:12]} |"
                )
    return "\n".join(lines) + "\n"


def plateau_table(families: dict[str, Any]) -> list[str]:
    """table3.md's lines giving each method's plateau check: its two log-step tenths' means, gain and tolerance."""
    lines = [
        "The trend check of each method (means of its mean curve over the last two tenths of its log-step span; "
        "plateaued when the gain is within the tolerance either way, fell when it is below minus the tolerance):",
        "",
        "| family | method | mean over the tenth before | mean over the last tenth | gain | tolerance (5% of rise) |",
        "|---|---|---|---|---|---|",
    ]
    for env_id in families_with_runs(families):
        for method, rec in families[env_id]["methods"].items():
            check = rec.get("plateau_check")
            if check is not None and check["last_tenth"] is not None:
                gain = check["last_tenth"] - check["tenth_before"]
                lines.append(
                    f"| {env_id} | {method} | {fmt(check['tenth_before'])} | {fmt(check['last_tenth'])} | "
                    f"{fmt(gain)} | {fmt(check['tolerance'])} |"
                )
    return lines


BATCH_STEPS = (1_000_000, 2_000_000, 5_000_000, 10_000_000, 20_000_000)  # where the two batches' curves are compared


def batch_comparison(ours: dict[str, Any], paper: dict[str, Any]) -> list[str]:
    """table3.md's lines comparing a run at ProMP's own batch (40 tasks x 20 episodes) with the same method and
    seed at ours (20 x 10): the return at the same env steps (interpolated in log steps), asymptote and trend."""
    label = f"{paper['env_id']} {paper['method']} seed {paper['seed']}"
    records = [family_results({paper["method"]: [run]})["methods"][paper["method"]] for run in (ours, paper)]
    batches = [f"{r['config']['meta_batch']} x {r['config']['episodes_per_task']}" for r in (ours, paper)]
    lines = [
        f"## The meta-batch: {label} at ProMP's batch against ours",
        "",
        f"Meta-test return (post-update) at the same meta-training env steps, batch {batches[0]} (the runs above) "
        f"against {batches[1]} (ProMP's run scripts; `{paper['command']}`):",
        "",
        f"| env steps | {batches[0]} | {batches[1]} |",
        "|---:|---:|---:|",
    ]
    for at in BATCH_STEPS:
        cells = [fmt(value_at(*curve_arrays(run["curve"]), at)) for run in (ours, paper)]
        lines.append(f"| {at:,} | {cells[0]} | {cells[1]} |")
    for batch, rec in zip(batches, records, strict=True):
        lines.append(
            f"| asymptote ({batch}) | {rec['asymptotic_return']:.1f} at {rec['steps_to_asymptote']:,} steps, "
            f"{rec['trend']} | |"
        )
    return lines


def run_totals(run: dict[str, Any]) -> dict[str, Any]:
    """A run's segments, budget, iterations, meta-train env steps and wall time, summed over its segments
    (``table3.py`` writes a ``segments`` list; a run without one is one segment, read from its last point)."""
    last = run["curve"][-1]
    iterations = last.get("iterations", last.get("updates", "—"))  # VIBMetaSAC's points count updates
    segments = run.get("segments") or []
    if not segments:
        return {
            "segments": 1,
            "budget_minutes": run.get("config", {}).get("budget_minutes", run.get("budget_minutes", "—")),
            "iterations": iterations,
            "env_steps": last["env_steps"],
            "wall_s": last.get("wall_s", "—"),
        }
    return {
        "segments": len(segments),
        "budget_minutes": round(sum(s["budget_minutes"] for s in segments), 1),
        "iterations": segments[-1].get("iterations_end", iterations),
        "env_steps": segments[-1]["env_steps_end"],
        "wall_s": round(sum(s["wall_s"] for s in segments), 1),
    }


def segment_rates(run: dict[str, Any]) -> str:
    """Each segment's env steps per wall second and wall seconds per iteration, with its commit ("—" for a run
    without a ``segments`` list, and per iteration for a resumed VIBMetaSAC run, whose segments count env steps)."""
    rates = []
    for seg in run.get("segments") or []:
        steps = seg["env_steps_end"] - seg["env_steps_start"]
        iterations = seg.get("iterations_end", 0) - seg.get("iterations_start", 0)
        per_iteration = f"{seg['wall_s'] / iterations:,.1f}" if iterations else "—"
        rates.append(f"{steps / seg['wall_s']:,.0f}, {per_iteration} ({seg['commit'][:7]})")
    return "; ".join(rates) or "—"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs-dir", type=Path, nargs="+", default=[RESULTS / "table3_runs"])
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--paper-batch-dir",
        type=Path,
        default=RESULTS / "table3_paper_batch",
        help="runs at ProMP's own batch (40 x 20), each compared with the same method and seed at ours",
    )
    parser.add_argument("--notes", type=Path, help="a markdown file appended to table3.md (scaling, paper budget)")
    parser.add_argument("--readme", type=Path, help="also write the compact table between README.md's markers")
    args = parser.parse_args()
    command = "python " + " ".join(sys.argv)
    readme = None if args.readme is None else readme_parts(args.readme)  # checked before any output is written
    left_out: list[str] = []
    runs = load_runs(args.runs_dir, left_out=left_out)
    families = {env_id: family_results(env_runs) for env_id, env_runs in runs.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    for env_id, family in families.items():
        plot_family(env_id, family, args.out / f"table3_{short(env_id)}.png")
        merge_summary(args.out / "summary.json", env_id, family)
    for name in PAPER_FIGURES:
        plot_paper_figure(name, families, args.out / f"{name}.png")
    text = markdown(runs, families, command)
    if left_out:
        text += f"\nLeft out, a segment still running (it joins when the segment ends): {', '.join(left_out)}.\n"
    cut = [
        f"{short(env_id)} seed {seed} ({steps:,} env steps)"
        for env_id, family in families.items()
        for seed, steps in family["methods"].get(OURS, {}).get("short_seeds", {}).items()
    ]
    if cut:
        text += f"\nLeft out of VIBMetaSAC's curve until they reach {COMPARED_AT:,} env steps: {', '.join(cut)}.\n"
    for paper in (p for runs_of in load_runs([args.paper_batch_dir]).values() for ps in runs_of.values() for p in ps):
        same = [r for r in runs.get(paper["env_id"], {}).get(paper["method"], []) if r["seed"] == paper["seed"]]
        if same:
            text += "\n" + "\n".join(batch_comparison(same[0], paper)) + "\n"
    if args.notes is not None:
        text += "\n" + args.notes.read_text()
    (args.out / "table3.md").write_text(text)
    if readme is not None:
        head, tail = readme
        args.readme.write_text(head + readme_table(families) + tail)
    print(text)


if __name__ == "__main__":
    main()
