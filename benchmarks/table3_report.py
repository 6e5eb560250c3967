"""Merge the Table 3 runs, compute the paper's Section 4.2 ratio, write table3.md, one figure per family, summary.json.

    python benchmarks/table3_report.py [--runs-dir benchmarks/results/table3_runs ...] [--out benchmarks/results] \
        [--notes benchmarks/results/table3_notes.md] [--readme README.md]

Reads every ``<env>_<method>_seed<k>.json`` of the run directories (``benchmarks/table3.py`` writes MAML-TRPO,
ProMP and RL2 runs; VIBMetaSAC's come from ``benchmarks/pearl_curve.py`` in the same shape) and works with any
subset of them. ``--readme`` also writes the compact table of the README's "Reproducing the paper" section, between
its two marker lines (``README_BEGIN``, ``README_END``), so the README's figures are the report's.

Definitions (written into table3.md):

- A method's curve on a family: the mean over seeds (and std) of the meta-test return against meta-training env
  steps, each seed's curve interpolated (linearly in log steps) onto the union of their meta-test steps, within
  the steps every seed reached.
- A baseline's asymptote: the mean of its mean curve over its last ``max(2, ceil(10%))`` meta-test points. Its
  steps to the asymptote: the first meta-test point at which the mean curve reaches it. It has *plateaued* when,
  on the curve interpolated linearly in log steps, its mean over the last tenth of its log-step span exceeds its
  mean over the tenth before by at most 5% of the curve's rise (asymptote minus first point); else its asymptote is
  not reached yet and the ratio is marked a lower bound. The check spans log steps, not meta-test points, so that
  it does not depend on where runs placed their meta-tests (a resumed run adds one at each segment's end).
- Ratio (Section 4.2): a baseline's steps to its asymptote / the steps at which VIBMetaSAC's mean curve (PEARL
  protocol ``return``) first reaches that return. Also a lower bound when VIBMetaSAC reaches it at its first
  meta-test point, marked "at VIBMetaSAC's first meta-test" (summary.json: ``times_at_first_meta_test`` lists those
  baselines): such a bound compares the baseline's asymptote with VIBMetaSAC's starting level, not with anything
  VIBMetaSAC learned; undefined when VIBMetaSAC never reaches it, and when the baseline's asymptote is not above its
  own first meta-test (it has not learned yet: on a flat curve the steps to the asymptote are where noise first
  touches it, so a ratio would measure noise).
- VIBMetaSAC's curve gets the same plateau check (5% of its rise from its first meta-test), so that where it never
  reaches a baseline's asymptote the report says whether it has plateaued below it or is still rising.
- Beside it, the same ratio read from VIBMetaSAC's Algorithm 2 curve (``algorithm2_return``: the paper's
  meta-test, z re-inferred after every episode, episode 3), dashed in the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from summary import update_summary

from sb3_vib.plotting import curve_figure, plot_band, save_curve_figure

RESULTS = Path(__file__).parent / "results"
FAMILIES = [
    "HalfCheetahVel-v0",
    "Walker2dVel-v0",
    "AntFwdBack-v0",
    "Walker2dParams-v0",
    "AntParams-v0",
    "HumanoidDir-v0",
]
PAPER_RATIO = {
    "Walker2dVel-v0": 5000,
    "HalfCheetahVel-v0": 4000,
    "AntFwdBack-v0": 2500,
    "HumanoidDir-v0": 5000,
    "Walker2dParams-v0": 200,
    "AntParams-v0": 200,
}
BASELINES = ("MAML-TRPO", "ProMP", "RL2")
OURS = "VIBMetaSAC"
ALGORITHM2 = "algorithm2_return"  # VIBMetaSAC's second reading of each meta-test (pearl_curve.py writes both)
PLATEAU_TOLERANCE = 0.05
PLATEAU_SPAN = 0.1  # the plateau check's window: a tenth of the curve's log-step span
PLATEAU_GRID = 201  # evenly spaced log steps the check averages over (20 per window)
README_BEGIN = "<!-- the table below is written by benchmarks/table3_report.py --readme README.md -->"
README_END = "<!-- end of table3_report.py's table -->"


def load_runs(dirs: list[Path]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``{env_id: {method: [run, ...]}}`` from every run JSON with a non-empty curve (later dirs win per file)."""
    by_name: dict[str, dict[str, Any]] = {}
    for d in dirs:
        for path in sorted(d.glob("*_seed*.json")):
            run = json.loads(path.read_text())
            if run.get("curve"):
                by_name[path.name] = run
    runs: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for run in by_name.values():
        runs[run["env_id"]][run["method"]].append(run)
    return runs


def mean_curve(runs: list[dict[str, Any]], key: str = "return") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean, std) over seeds, interpolated in log steps on the union of steps all seeds cover."""
    curves = [
        (np.array([p["env_steps"] for p in r["curve"]], float), np.array([p[key] for p in r["curve"]], float))
        for r in runs
    ]
    low, high = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    grid = np.unique(np.concatenate([c[0] for c in curves]))
    grid = grid[(grid >= low) & (grid <= high)]
    values = np.stack([np.interp(np.log(grid), np.log(s), v) for s, v in curves])
    return grid, values.mean(0), values.std(0)


def asymptote(steps: np.ndarray, mean: np.ndarray) -> dict[str, Any]:
    """The asymptote of a mean curve, the steps that first reach it, and whether the curve has plateaued."""
    window = max(2, math.ceil(0.1 * len(mean)))
    value = float(mean[-window:].mean())
    rise = value - float(mean[0])
    reached = int(np.flatnonzero(mean >= value)[0])
    last, before = last_span_means(steps, mean) if len(mean) > 2 else (None, None)
    tolerance = PLATEAU_TOLERANCE * abs(rise)
    return {
        "asymptotic_return": value,
        "steps_to_asymptote": int(steps[reached]),
        "plateaued": last is not None and last - before <= tolerance,
        "learned": rise > 0,
        "plateau_check": {"last_tenth": last, "tenth_before": before, "tolerance": tolerance},
    }


def last_span_means(steps: np.ndarray, mean: np.ndarray) -> tuple[float, float]:
    """The curve's means over the last ``PLATEAU_SPAN`` of its log-step span and over the span before it.

    Both means are taken on the curve interpolated linearly in log steps (as seeds are merged) at evenly spaced log
    steps, so they weigh each stretch of log steps alike however densely runs placed their meta-tests there: counted
    in meta-test points, the extra points at the ends of a resumed run's segments would shrink the window to a short
    stretch of steps on which a still-rising curve looks flat.
    """
    log_steps = np.log(steps)
    grid = np.linspace(log_steps[0], log_steps[-1], PLATEAU_GRID)
    curve = np.interp(grid, log_steps, mean)
    span = PLATEAU_SPAN * (log_steps[-1] - log_steps[0])
    last = grid >= log_steps[-1] - span
    before = (grid >= log_steps[-1] - 2 * span) & ~last
    return float(curve[last].mean()), float(curve[before].mean())


def first_reach(steps: np.ndarray, mean: np.ndarray, target: float) -> tuple[int | None, bool]:
    """(steps at which ``mean`` first reaches ``target`` or None, whether that is its first point)."""
    hits = np.flatnonzero(mean >= target)
    return (int(steps[hits[0]]), bool(hits[0] == 0)) if len(hits) else (None, False)


def family_results(env_runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per method: seeds, curve, asymptote; per baseline: the ratio against VIBMetaSAC where it is defined."""
    out: dict[str, Any] = {"methods": {}, "ratios": {}, "ratios_algorithm2": {}}
    for method, runs in env_runs.items():
        steps, mean, std = mean_curve(runs)
        record = {
            "seeds": sorted(r["seed"] for r in runs),
            "meta_train_env_steps": int(steps[-1]),
            "complete": all(r.get("complete") for r in runs),
            "curve": [
                {"env_steps": int(s), "return": float(m), "std": float(d)}
                for s, m, d in zip(steps, mean, std, strict=True)
            ],
        }
        check = asymptote(steps, mean)
        if method != OURS:
            record.update(check)
        else:  # VIBMetaSAC's own asymptote is no Table 3 figure, its plateau check is
            record.update(plateaued=check["plateaued"], plateau_check=check["plateau_check"])
            if all(ALGORITHM2 in p for r in runs for p in r["curve"]):
                a2_steps, a2_mean, _ = mean_curve(runs, ALGORITHM2)
                record["algorithm2_curve"] = [
                    {"env_steps": int(s), "return": float(m)} for s, m in zip(a2_steps, a2_mean, strict=True)
                ]
        out["methods"][method] = record
    ours = out["methods"].get(OURS)
    if ours is None:
        return out
    readings = {"ratios": ours["curve"], "ratios_algorithm2": ours.get("algorithm2_curve")}
    for key, curve in readings.items():
        if curve is None:
            continue
        steps, mean = curve_arrays(curve)
        plateaued = asymptote(steps, mean)["plateaued"]  # once per reading, for every baseline's ratio
        for method in (m for m in BASELINES if m in out["methods"]):
            out[key][method] = {**section_4_2_ratio(out["methods"][method], steps, mean), "vib_plateaued": plateaued}
    return out


def curve_arrays(curve: list[dict[str, Any]], key: str = "return") -> tuple[np.ndarray, np.ndarray]:
    """(env steps, ``key``) of a mean curve as family_results records it."""
    return np.array([p["env_steps"] for p in curve], float), np.array([p[key] for p in curve], float)


def section_4_2_ratio(base: dict[str, Any], steps: np.ndarray, mean: np.ndarray) -> dict[str, Any]:
    """A baseline's steps to its asymptote over the steps at which VIBMetaSAC's mean curve first reaches it."""
    ours_steps, at_first = first_reach(steps, mean, base["asymptotic_return"])
    defined = ours_steps is not None and base["learned"]
    ratio = base["steps_to_asymptote"] / ours_steps if defined else None
    lower = ratio is not None and (not base["plateaued"] or at_first)
    return {
        "ratio": ratio,
        "lower_bound": lower,
        "vib_steps": ours_steps,
        "at_first_meta_test": at_first,
        "baseline_learned": base["learned"],
    }


def merge_summary(path: Path, env_id: str, family: dict[str, Any]) -> None:
    """Update only this script's keys of ``env_id`` in ``summary.json`` (the baselines' records and ratios)."""
    keys = ("seeds", "meta_train_env_steps", "asymptotic_return", "steps_to_asymptote", "plateaued", "learned", "curve")
    entries: dict[str, Any] = {}
    for method in BASELINES:
        if method in family["methods"]:
            entries[method] = {k: family["methods"][method][k] for k in keys}
            # the summary's curve shape (as VIBMetaSAC's): [[env_steps, mean return], ...]
            entries[method]["curve"] = [[p["env_steps"], p["return"]] for p in entries[method]["curve"]]
            seeds = entries[method]["seeds"]
            entries[method]["seeds"] = len(seeds) if isinstance(seeds, list) else seeds  # n, as VIBMetaSAC's
    present = [m for m in BASELINES if m in family["methods"]]  # a baseline without runs here keeps its keys
    lower, at_first = False, []
    for method in present:
        ratio = family["ratios"].get(method, {}).get("ratio")
        if ratio is not None:
            entries[f"times_vs_{method}"] = ratio
            lower = lower or family["ratios"][method]["lower_bound"]
            if family["ratios"][method]["at_first_meta_test"]:
                at_first.append(method)
    if lower:
        entries["times_lower_bound"] = True
    if at_first:
        entries["times_at_first_meta_test"] = at_first
    family_keys = ("times_lower_bound", "times_at_first_meta_test")
    drop = tuple(f"times_vs_{m}" for m in present) + (family_keys if present else ())
    if entries or drop:
        update_summary(env_id, entries, path, drop)


def plot_family(env_id: str, family: dict[str, Any], path: Path) -> None:
    fig, ax = curve_figure()
    colors = {"VIBMetaSAC": "tab:red", "MAML-TRPO": "tab:blue", "ProMP": "tab:green", "RL2": "tab:purple"}
    for method, rec in family["methods"].items():
        (steps, mean), std = curve_arrays(rec["curve"]), curve_arrays(rec["curve"], "std")[1]
        color, n = colors.get(method, "black"), len(rec["seeds"])
        plot_band(ax, steps, mean, std, color, f"{method} ({n} seed{'s' * (n > 1)})")
        if "algorithm2_curve" in rec:
            ax.plot(
                *curve_arrays(rec["algorithm2_curve"]),
                color=color,
                linestyle="--",
                linewidth=1.2,
                label=f"{method}, Algorithm 2 reading",
            )
        if "asymptotic_return" in rec:
            ax.axhline(rec["asymptotic_return"], color=color, linestyle=":", linewidth=1.5)
    ax.set_xscale("log")
    save_curve_figure(
        fig, ax, path, f"{env_id}: mean ± 1 std over seeds, asymptotes dotted", "meta-test return (held-out tasks)"
    )


def _ratio_cell(r: dict[str, Any] | None) -> str:
    """A baseline's ratio cell (``r`` None: the family has no VIBMetaSAC run)."""
    if r is None:
        return "no VIBMetaSAC run"
    if not r["baseline_learned"]:
        return "none: the baseline is not above its first meta-test yet"
    if r["ratio"] is None:
        if r["vib_plateaued"]:
            return "VIBMetaSAC does not reach it: its curve has plateaued below it"
        return "VIBMetaSAC does not reach it yet: its curve is still rising"
    first = " (at VIBMetaSAC's first meta-test)" if r["at_first_meta_test"] else ""
    return _ratio_value(r) + first


def _ratio_value(r: dict[str, Any]) -> str:
    """A defined ratio as a number, ">= " before a lower bound."""
    return (">= " if r["lower_bound"] else "") + f"{r['ratio']:,.1f}"


def _paper_cell(env_id: str, method: str) -> str:
    """The paper's Table 3 value (it reports ratios against MAML and ProMP only)."""
    return f"≈{PAPER_RATIO[env_id]}" if method in ("MAML-TRPO", "ProMP") and env_id in PAPER_RATIO else ""


def _family_order(env_ids: set[str]) -> list[str]:
    """The paper's families in its order (each one, with runs or not), then any other family with runs."""
    return FAMILIES + sorted(env_ids - set(FAMILIES))


def _families_with_runs(families: dict[str, Any]) -> list[str]:
    """The env ids of ``families`` in :func:`_family_order`."""
    return [e for e in _family_order(set(families)) if e in families]


def _fmt(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{x:,.{digits}f}"


def markdown(runs: dict[str, dict[str, list[dict[str, Any]]]], families: dict[str, Any], command: str) -> str:
    lines = [
        "# Table 3: meta-training sample efficiency against MAML-TRPO, ProMP (and RL2)",
        "",
        f"Command: `{command}` (merges every run in the run directories; each run's own command is listed below).",
        "",
        __doc__.split("Definitions (written into table3.md):", 1)[1].strip(),
        "",
        "| family | method | seeds | meta-train env steps | asymptotic return | steps to asymptote | plateaued "
        "| VIBMetaSAC steps to it | ratio (ours) | Algorithm 2 reading: steps to it, ratio | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id in _family_order(set(runs)):
        family = families.get(env_id)
        if family is None:
            lines.append(f"| {env_id} | no runs yet | | | | | | | | | ≈{PAPER_RATIO.get(env_id, '—')} |")
            continue
        for method, rec in family["methods"].items():
            r = family["ratios"].get(method)
            ratio = "" if method == OURS else _ratio_cell(r)
            vib_steps = _fmt(None if r is None else r["vib_steps"], 0)
            a2 = family["ratios_algorithm2"].get(method)
            algorithm2 = "" if a2 is None else f"{_fmt(a2['vib_steps'], 0)}, {_ratio_cell(a2)}"
            paper = _paper_cell(env_id, method)
            lines.append(
                f"| {env_id} | {method} | {len(rec['seeds'])} | {rec['meta_train_env_steps']:,} | "
                f"{_fmt(rec.get('asymptotic_return'))} | {_fmt(rec.get('steps_to_asymptote'), 0)} | "
                f"{'yes' if rec['plateaued'] else 'no'} | {vib_steps} | "
                f"{ratio} | {algorithm2} | {paper} |"
            )
    lines += [
        "",
        *plateau_table(families),
        "",
        "## Runs",
        "",
        "A run resumed across sessions (`table3.py --resume`) lists its segments' totals and its first command, "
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
        "The plateau check of each method (means of its mean curve over the last two tenths of its log-step span):",
        "",
        "| family | method | mean over the tenth before | mean over the last tenth | gain | tolerance (5% of rise) |",
        "|---|---|---|---|---|---|",
    ]
    for env_id in _families_with_runs(families):
        for method, rec in families[env_id]["methods"].items():
            check = rec.get("plateau_check")
            if check is not None and check["last_tenth"] is not None:
                gain = check["last_tenth"] - check["tenth_before"]
                lines.append(
                    f"| {env_id} | {method} | {_fmt(check['tenth_before'])} | {_fmt(check['last_tenth'])} | "
                    f"{_fmt(gain)} | {_fmt(check['tolerance'])} |"
                )
    return lines


def readme_table(families: dict[str, Any]) -> str:
    """The README's compact Table 3: per family and method the seeds, the env steps, the return the ratio reads (a
    baseline's asymptote, VIBMetaSAC's last meta-test) and the ratio, as in table3.md."""
    lines = [
        "| family | method | seeds | meta-train env steps | return | ratio (ours) | paper |",
        "|---|---|---:|---:|---|---|---:|",
    ]
    for env_id in _families_with_runs(families):
        family = families[env_id]
        for method, rec in family["methods"].items():
            if method == OURS:
                plateau = "plateaued" if rec["plateaued"] else "still rising"
                reading = f"{rec['curve'][-1]['return']:.1f} at its last meta-test (PEARL protocol; {plateau})"
                ratio = ""
            else:
                plateau = "plateaued" if rec["plateaued"] else "not plateaued"
                plateau = plateau if rec["learned"] else "not above its first meta-test"
                reading = f"{rec['asymptotic_return']:.1f} asymptote ({plateau})"
                ratio = _ratio_cell(family["ratios"].get(method))
            lines.append(
                f"| {env_id} | {method} | {len(rec['seeds'])} | {rec['meta_train_env_steps'] / 1e6:.2f}M | "
                f"{reading} | {ratio} | {_paper_cell(env_id, method)} |"
            )
    return "\n".join(lines) + "\n\n" + ratio_kinds(families) + "\n\n"


RATIO_KINDS = {
    "exact": "Exact ratios (the baseline plateaued)",
    "learned": "lower bounds (the baseline still rising) at a return VIBMetaSAC learned to reach",
    "first": "lower bounds at VIBMetaSAC's first meta-test (its starting level: they say nothing yet against the "
    "paper's values)",
    "none": "no ratio",
}


def ratio_kind(r: dict[str, Any]) -> str:
    """Which of :data:`RATIO_KINDS` a ratio record is."""
    if r["ratio"] is None:
        return "none"
    return "first" if r["at_first_meta_test"] else "learned" if r["lower_bound"] else "exact"


def ratio_kinds(families: dict[str, Any]) -> str:
    """One paragraph under the README table: the ratios grouped by :func:`ratio_kind` (kinds with none left out)."""
    kinds: dict[str, list[str]] = {kind: [] for kind in RATIO_KINDS}
    for env_id in _families_with_runs(families):
        for method, r in families[env_id]["ratios"].items():
            kind = ratio_kind(r)
            value = _ratio_cell(r) if kind == "none" else _ratio_value(r)
            kinds[kind].append(f"{env_id.removesuffix('-v0')} {method} ({value})")
    parts = [f"{RATIO_KINDS[kind]}: {'; '.join(names)}" for kind, names in kinds.items() if names]
    return ". ".join(p[0].upper() + p[1:] for p in parts) + "."


def readme_parts(path: Path) -> tuple[str, str]:
    """The text of ``path`` before its table (through ``README_BEGIN``) and after it (from ``README_END``)."""
    text = path.read_text()
    begin, end = text.find(README_BEGIN), text.find(README_END)
    if text.count(README_BEGIN) != 1 or text.count(README_END) != 1 or begin > end:
        raise SystemExit(
            f"{path}: --readme replaces the table between the lines\n  {README_BEGIN}\n  {README_END}\n"
            "which must each appear once, in that order; add them where the table goes, or leave out --readme."
        )
    return text[: begin + len(README_BEGIN)] + "\n", text[end:]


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
    parser.add_argument("--notes", type=Path, help="a markdown file appended to table3.md (scaling, paper budget)")
    parser.add_argument("--readme", type=Path, help="also write the compact table between README.md's markers")
    args = parser.parse_args()
    command = "python " + " ".join(sys.argv)
    readme = None if args.readme is None else readme_parts(args.readme)  # checked before any output is written
    runs = load_runs(args.runs_dir)
    families = {env_id: family_results(env_runs) for env_id, env_runs in runs.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    for env_id, family in families.items():
        plot_family(env_id, family, args.out / f"table3_{env_id.removesuffix('-v0')}.png")
        merge_summary(args.out / "summary.json", env_id, family)
    text = markdown(runs, families, command)
    if args.notes is not None:
        text += "\n" + args.notes.read_text()
    (args.out / "table3.md").write_text(text)
    if readme is not None:
        head, tail = readme
        args.readme.write_text(head + readme_table(families) + tail)
    print(text)


if __name__ == "__main__":
    main()
