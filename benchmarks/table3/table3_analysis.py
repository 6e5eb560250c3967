"""The Section 4.2 reading of the Table 3 runs: merged curves, asymptotes, the plateau check, the ratio.

Used by ``benchmarks/table3/table3_report.py``, which writes what this computes into table3.md, the figures,
summary.json and the README.

Definitions (written into table3.md):

- A method's curve on a family: the mean over seeds (and std) of the meta-test return against meta-training env
  steps, each seed's curve interpolated (linearly in log steps) onto the union of their meta-test steps, within
  the steps every seed reached. VIBMetaSAC's merges the seeds that reached 500k env steps (or, where none has,
  the longest's last meta-test, within 5%): a seed stopped early, in its first segment, would cut it short.
- A baseline's asymptote: the mean of its mean curve over its last ``max(2, ceil(10%))`` scheduled meta-test points:
  the meta-tests that close a resumed run's segments (``"segment_end"``) are plotted but kept out of the window (and
  of the trend check), where one per segment would crowd it. Its steps to the asymptote: where the mean curve first
  reaches it, interpolated linearly in log steps between the two meta-tests around the crossing (as for
  VIBMetaSAC's below).
- Its trend, on the curve interpolated linearly in log steps: the gain of its mean over the last tenth of its
  log-step span over its mean over the tenth before, against a tolerance of 5% of the curve's rise (asymptote minus
  first point). *Plateaued* when the gain is within the tolerance either way; *still rising* when it is above it (the
  asymptote is not reached yet and the ratio is marked a lower bound); *fell in its last tenth* when it is below
  minus the tolerance: the run's last points are below the level it held, so the mean of its last points is no
  asymptote and no ratio is read from it until a longer run settles. The check spans log steps, not meta-test
  points, so that it does not depend on where runs placed their meta-tests (a resumed run adds one at each
  segment's end).
- Ratio (Section 4.2): a baseline's steps to its asymptote / the steps at which VIBMetaSAC's mean curve (PEARL
  protocol ``return``) first reaches that return, interpolated linearly in log steps between the meta-test before
  the crossing and the one at it (not the later meta-test's steps, which would shrink the ratio by up to the
  meta-test spacing). Also a lower bound when VIBMetaSAC reaches it at its first meta-test point, marked "at
  VIBMetaSAC's first meta-test" (summary.json gives no ``times_vs_<method>`` for it, but ``times_vs_<method>_none``
  with the bound): such a bound compares the baseline's asymptote with VIBMetaSAC's starting level, not with
  anything VIBMetaSAC learned; undefined when VIBMetaSAC never reaches it, when the baseline's asymptote is not
  above its own first meta-test (it has not learned yet: on a flat curve the steps to the asymptote are where noise
  first touches it, so a ratio would measure noise), and when the baseline fell in its last tenth.
- VIBMetaSAC's curve gets the same trend check (5% of its rise from its first meta-test), so that where it never
  reaches a baseline's asymptote the report says whether it has plateaued below it, is still rising or fell.
- Beside it, the same ratio read from VIBMetaSAC's Algorithm 2 curve (``algorithm2_return``: the paper's
  meta-test, z re-inferred after every episode, episode 3), dashed in the figures.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

BASELINES = ("MAML-TRPO", "ProMP", "RL2")
OURS = "VIBMetaSAC"
ALGORITHM2 = "algorithm2_return"  # VIBMetaSAC's second reading of each meta-test (pearl_curve.py writes both)
PLATEAU_TOLERANCE = 0.05
PLATEAU_SPAN = 0.1  # the trend check's window: a tenth of the curve's log-step span
PLATEAU_GRID = 201  # evenly spaced log steps the check averages over (20 per window)
COMPARED_AT = 500_000  # the env steps every VIBMetaSAC seed is run to (issue 48): its curve merges the seeds there


def in_progress(run: dict[str, Any]) -> bool:
    """Whether a run's last segment is still running (or was killed before it closed): it has not written what
    stopped it. Such a run joins the report when its segment ends, so that a seed half-way through a segment does
    not cut the mean over seeds short."""
    segments = run.get("segments") or []
    return bool(segments) and segments[-1].get("stopped_by") is None


def load_runs(
    dirs: list[Path], probes: bool = False, left_out: list[str] | None = None
) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``{env_id: {method: [run, ...]}}`` from every run JSON with a non-empty curve (later dirs win per file), less
    the runs :func:`in_progress` (their file names appended to ``left_out`` where given; an earlier dir's closed copy
    of such a run stays).

    A curve keeps its probes (``table3.py --probe-factor``: meta-tests off the log schedule) only with ``probes``:
    the report's asymptote is the mean of the schedule's last points, which probes would crowd."""
    by_name: dict[str, dict[str, Any]] = {}
    for d in dirs:
        for path in sorted(d.glob("*_seed*.json")):
            run = json.loads(path.read_text())
            run["curve"] = [p for p in run.get("curve", []) if probes or not p.get("probe")]
            if not run["curve"]:
                continue
            if in_progress(run):
                if left_out is not None:
                    left_out.append(path.name)
                continue
            by_name[path.name] = run
    runs: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for run in by_name.values():
        runs[run["env_id"]][run["method"]].append(run)
    return runs


def full_seeds(runs: list[dict[str, Any]]) -> list[int]:
    """The runs whose last meta-test reached ``COMPARED_AT`` or, where the longest run stops short of it, the
    longest run's last meta-test, within 5%: the VIBMetaSAC seeds its curve merges, so that a seed stopped early
    (a first segment) does not cut the curve to its own steps."""
    longest = max(r["curve"][-1]["env_steps"] for r in runs)
    reach = min(longest, COMPARED_AT)
    return [i for i, r in enumerate(runs) if r["curve"][-1]["env_steps"] >= 0.95 * reach]


def mean_curve(
    runs: list[dict[str, Any]], key: str = "return", scheduled: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean, std) over seeds, interpolated in log steps on the union of steps all seeds cover; with
    ``scheduled``, each seed's segment-end meta-tests left out (:func:`scheduled_points`)."""
    points = [scheduled_points(r["curve"]) if scheduled else r["curve"] for r in runs]
    curves = [(np.array([p["env_steps"] for p in c], float), np.array([p[key] for p in c], float)) for c in points]
    low, high = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    grid = np.unique(np.concatenate([c[0] for c in curves]))
    grid = grid[(grid >= low) & (grid <= high)]
    values = np.stack([np.interp(np.log(grid), np.log(s), v) for s, v in curves])
    return grid, values.mean(0), values.std(0)


def scheduled_points(curve: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A run's meta-tests on its log schedule: those closing a segment left out, unless fewer than two would
    remain (a run of one short segment)."""
    kept = [p for p in curve if not p.get("segment_end")]
    return kept if len(kept) >= 2 else curve


def asymptote(steps: np.ndarray, mean: np.ndarray) -> dict[str, Any]:
    """The asymptote of a mean curve, the steps that first reach it, and the curve's trend (:func:`trend`)."""
    window = max(2, math.ceil(0.1 * len(mean)))
    value = float(mean[-window:].mean())
    rise = value - float(mean[0])
    reached, _ = first_reach(steps, mean, value)
    last, before = last_span_means(steps, mean) if len(mean) > 2 else (None, None)
    tolerance = PLATEAU_TOLERANCE * abs(rise)
    verdict = trend(last, before, tolerance)
    return {
        "asymptotic_return": value,
        "steps_to_asymptote": reached,
        "plateaued": verdict == "plateaued",
        "trend": verdict,
        "learned": rise > 0,
        "plateau_check": {"last_tenth": last, "tenth_before": before, "tolerance": tolerance},
    }


def trend(last: float | None, before: float | None, tolerance: float) -> str:
    """The curve's trend from its last tenth's mean against the tenth before's: "plateaued" within ``tolerance``
    either way, "rising" above it, "fell" below it. A curve of two points or fewer has no tenths to compare:
    "rising", as nothing says it has settled."""
    if last is None or before is None or last - before > tolerance:
        return "rising"
    return "fell" if last - before < -tolerance else "plateaued"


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


def value_at(steps: np.ndarray, values: np.ndarray, at: float) -> float | None:
    """``values`` at ``at`` env steps, interpolated linearly in log steps between the points around it (as seeds are
    merged); None outside the steps the curve covers."""
    if len(steps) == 0 or not steps[0] <= at <= steps[-1]:
        return None
    return float(np.interp(np.log(at), np.log(steps), values))


def first_reach(steps: np.ndarray, mean: np.ndarray, target: float) -> tuple[int | None, bool]:
    """(steps at which ``mean`` first reaches ``target`` or None, whether that is its first point).

    Between the last point below ``target`` and the first at or above it, the crossing is interpolated linearly
    in log steps (the curve as seeds are merged), rounded to a whole env step."""
    hits = np.flatnonzero(mean >= target)
    if not len(hits):
        return None, False
    i = int(hits[0])
    if i == 0:
        return int(steps[0]), True
    fraction = (target - mean[i - 1]) / (mean[i] - mean[i - 1])
    log_step = np.log(steps[i - 1]) + fraction * (np.log(steps[i]) - np.log(steps[i - 1]))
    return round(float(np.exp(log_step))), False


def family_results(env_runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per method: seeds, curve, asymptote; per baseline: the ratio against VIBMetaSAC where it is defined."""
    out: dict[str, Any] = {"methods": {}, "ratios": {}, "ratios_algorithm2": {}}
    for method, runs in env_runs.items():
        short: dict[int, int] = {}
        if method == OURS:
            kept = full_seeds(runs)
            short = {r["seed"]: r["curve"][-1]["env_steps"] for i, r in enumerate(runs) if i not in kept}
            runs = [runs[i] for i in kept]
        steps, mean, std = mean_curve(runs)
        record = {
            "short_seeds": short,  # VIBMetaSAC's seeds left out of its curve: their last meta-test's env steps
            "seeds": sorted(r["seed"] for r in runs),
            "meta_train_env_steps": int(steps[-1]),
            "complete": all(r.get("complete") for r in runs),
            "curve": [
                {"env_steps": int(s), "return": float(m), "std": float(d)}
                for s, m, d in zip(steps, mean, std, strict=True)
            ],
        }
        check = asymptote(*mean_curve(runs, scheduled=True)[:2])
        if method != OURS:
            record.update(check)
        else:  # VIBMetaSAC's own asymptote is no Table 3 figure, its trend is
            record.update({k: check[k] for k in ("plateaued", "trend", "plateau_check")})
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
        vib_trend = asymptote(steps, mean)["trend"]  # once per reading, for every baseline's ratio
        for method in (m for m in BASELINES if m in out["methods"]):
            out[key][method] = {**section_4_2_ratio(out["methods"][method], steps, mean), "vib_trend": vib_trend}
    return out


def curve_arrays(curve: list[dict[str, Any]], key: str = "return") -> tuple[np.ndarray, np.ndarray]:
    """(env steps, ``key``) of a mean curve as family_results records it."""
    return np.array([p["env_steps"] for p in curve], float), np.array([p[key] for p in curve], float)


def section_4_2_ratio(base: dict[str, Any], steps: np.ndarray, mean: np.ndarray) -> dict[str, Any]:
    """A baseline's steps to its asymptote over the steps at which VIBMetaSAC's mean curve first reaches it (none
    for a baseline that fell in its last tenth: the mean of its last points is then no asymptote)."""
    ours_steps, at_first = first_reach(steps, mean, base["asymptotic_return"])
    fell = base["trend"] == "fell"
    defined = ours_steps is not None and base["learned"] and not fell
    ratio = base["steps_to_asymptote"] / ours_steps if defined else None
    lower = ratio is not None and (not base["plateaued"] or at_first)
    return {
        "ratio": ratio,
        "lower_bound": lower,
        "vib_steps": ours_steps,
        "at_first_meta_test": at_first,
        "baseline_learned": base["learned"],
        "baseline_fell": fell,
    }
