"""What Table 3 reads when a seed fell between two meta-tests, for each place the fall could have come.

table3.py meta-tests at log-spaced steps, so a run can drop far between two tests (ProMP's Walker2dParams seed 1:
387.1 at 68.9M env steps, 10.0 at its next test, 89.0M). The report interpolates in log steps between the two; this
script reads the family three ways with the report's own ``family_results``: the drop right after the earlier test,
the report's interpolation, and the earlier level held up to the later test. Where a rerun of the seed from a
checkpoint before the gap probed it (``table3.py --probe-factor``, in ``--probes``, default
``benchmarks/results/table3_probes``), and its scheduled tests retrace the run's, a fourth reading puts its probes
in the gap: where the fall came, measured. It writes the table with its command and date to
``benchmarks/results/table3_gap_<env>_<method>_seed<k>.md``.

    python benchmarks/table3_gap.py --env Walker2dParams-v0 --method ProMP --seed 1
"""

from __future__ import annotations

import argparse
import copy
import datetime
import math
import sys
from pathlib import Path
from typing import Any

from table3_analysis import family_results, load_runs

RESULTS = Path(__file__).parent / "results"
CASES = ("falls at once after the earlier test", "as interpolated (the report's reading)", "holds until the later test")
MEASURED = "as the rerun's probes measured it"
SAME_RETURN = 1e-6  # a retraced meta-test gives the same return up to float printing


def seed_run(env_runs: dict[str, list[dict[str, Any]]], method: str, seed: int) -> dict[str, Any] | None:
    return next((r for r in env_runs.get(method, []) if r["seed"] == seed), None)


def probing_segment(rerun: dict[str, Any]) -> dict[str, Any] | None:
    """The rerun's first segment run with ``--probe-factor`` (where its own measurements begin)."""
    return next((s for s in rerun["segments"] if s.get("probe_factor")), None)


def gap_index(curve: list[dict[str, Any]], after: int | None) -> int:
    """The index of the earlier test of the gap: the point at ``after`` env steps, else the one before the largest
    fall between consecutive tests."""
    if after is not None:
        hits = [i for i, p in enumerate(curve[:-1]) if p["env_steps"] == after]
        if not hits:
            steps = ", ".join(str(p["env_steps"]) for p in curve[:-1])
            raise SystemExit(f"--after {after} is no meta-test of this run (but its last); pick one of: {steps}")
        return hits[0]
    return min(range(len(curve) - 1), key=lambda i: curve[i + 1]["return"] - curve[i]["return"])


def probes_in_gap(run: dict[str, Any], rerun: dict[str, Any], i: int) -> list[dict[str, Any]]:
    """The probes that ``rerun`` (a probed rerun of ``run`` from one of its checkpoints) measured inside the gap
    after ``run``'s point ``i``, once every scheduled test it measured again is found to give ``run``'s own
    (same env steps, same return): only then are they probes of the same trajectory.

    :raises SystemExit: where the rerun retraced no scheduled test of ``run``, gave another return at one, or has no
        probe inside the gap
    """
    ours = {p["env_steps"]: p["return"] for p in run["curve"] if not p.get("probe")}
    probing = probing_segment(rerun)
    start = probing["env_steps_start"] if probing else math.inf
    again = [p for p in rerun["curve"] if p["env_steps"] > start and not (p.get("probe") or p.get("segment_end"))]
    retraced = [p for p in again if p["env_steps"] in ours]
    differ = [p for p in again if abs(ours.get(p["env_steps"], math.inf) - p["return"]) > SAME_RETURN]
    if not retraced or differ:
        where = ", ".join(f"{p['env_steps']:,} ({p['return']:.3f})" for p in differ) or "none of its steps"
        raise SystemExit(
            f"the probed rerun did not retrace the run: its scheduled tests at {where} are not the run's. Rerun it "
            "from one of the run's checkpoints, with the same code and config, on the same kind of CPU"
        )
    earlier, later = run["curve"][i]["env_steps"], run["curve"][i + 1]["env_steps"]
    inside = [p for p in rerun["curve"] if p.get("probe") and earlier < p["env_steps"] < later]
    if not inside:
        raise SystemExit(f"the probed rerun has no probe between {earlier:,} and {later:,} env steps")
    return inside


def with_gap_filled(
    curve: list[dict[str, Any]], i: int, case: str, probes: list[dict[str, Any]] | None = None
) -> list[dict[str, Any]]:
    """``curve`` with the gap after point ``i`` filled as ``case`` says (``CASES``, or ``MEASURED`` with the
    ``probes`` inside it)."""
    curve = copy.deepcopy(curve)
    earlier, later = curve[i], curve[i + 1]
    if case == CASES[0]:
        curve.insert(i + 1, {**later, "env_steps": earlier["env_steps"] + 1})
    elif case == CASES[2]:
        curve.insert(i + 1, {**earlier, "env_steps": later["env_steps"] - 1})
    elif case == MEASURED:
        curve[i + 1 : i + 1] = copy.deepcopy(probes or [])
    return curve


def readings(
    env_runs: dict[str, list[dict[str, Any]]],
    method: str,
    seed: int,
    i: int,
    probes: list[dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Per case (and the measured one, given the ``probes`` in the gap): the baseline's asymptote, steps to it,
    trend and both ratios against VIBMetaSAC."""
    out = []
    for case in (*CASES, MEASURED) if probes else CASES:
        runs = {m: list(rs) for m, rs in env_runs.items()}
        runs[method] = [
            {**r, "curve": with_gap_filled(r["curve"], i, case, probes)} if r["seed"] == seed else r
            for r in runs[method]
        ]
        family = family_results(runs)
        rec = family["methods"][method]
        ratios = [family[k].get(method, {}) for k in ("ratios", "ratios_algorithm2")]
        out.append({"case": case, **{k: rec[k] for k in ("asymptotic_return", "steps_to_asymptote", "trend")}})
        out[-1]["ratios"] = [(r.get("ratio"), r.get("vib_steps")) for r in ratios]
    return out


def _ratio(ratio: float | None, vib_steps: int | None) -> str:
    return "none" if ratio is None else f"{ratio:.1f} ({vib_steps:,})"


def markdown(
    rows: list[dict[str, Any]],
    gap: tuple[dict[str, Any], dict[str, Any]],
    command: str,
    probes: list[dict[str, Any]] | None = None,
    rerun: dict[str, Any] | None = None,
) -> str:
    earlier, later = gap
    lines = [
        f"Command: `{command}` ({datetime.datetime.now(datetime.UTC).date()})",
        "",
        f"The gap: {earlier['return']:.1f} at {earlier['env_steps']:,} env steps, {later['return']:.1f} at"
        f" {later['env_steps']:,}.",
        "",
    ]
    if probes and rerun:
        segment = probing_segment(rerun)
        assert segment is not None, "probes_in_gap found the rerun's own tests after its probing segment's start"
        lines += [
            f"The rerun's probes in the gap (`{segment['command']}`, {segment['date'][:10]}; its scheduled tests"
            " gave the run's own returns):",
            "",
            "| env steps | return | pre-update return |",
            "|---|---|---|",
            *(f"| {p['env_steps']:,} | {p['return']:.1f} | {p['pre_update_return']:.1f} |" for p in probes),
            "",
        ]
    lines += [
        "| the seed in the gap | asymptote | first reached | trend | ratio (PEARL protocol, at) | Algorithm 2 (at) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        (pearl, a2) = r["ratios"]
        lines.append(
            f"| {r['case']} | {r['asymptotic_return']:.1f} | {r['steps_to_asymptote']:,} | {r['trend']} |"
            f" {_ratio(*pearl)} | {_ratio(*a2)} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", required=True, help="env id, e.g. Walker2dParams-v0")
    parser.add_argument("--method", required=True, help="the baseline, e.g. ProMP")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--after", type=int, help="env steps of the gap's earlier meta-test (default: largest fall)")
    parser.add_argument("--runs-dir", type=Path, default=RESULTS / "table3_runs")
    parser.add_argument("--probes", type=Path, default=RESULTS / "table3_probes", help="probed reruns' run JSONs")
    parser.add_argument("--out", type=Path, help="default: benchmarks/results/table3_gap_<env>_<method>_seed<k>.md")
    args = parser.parse_args()
    env_runs = load_runs([args.runs_dir]).get(args.env, {})
    run = seed_run(env_runs, args.method, args.seed)
    if run is None or len(run["curve"]) < 2:
        raise SystemExit(f"no {args.method} run of {args.env} seed {args.seed} with 2 meta-tests in {args.runs_dir}")
    i = gap_index(run["curve"], args.after)
    rerun = seed_run(load_runs([args.probes], probes=True).get(args.env, {}), args.method, args.seed)
    probes = probes_in_gap(run, rerun, i) if rerun else None
    text = markdown(
        readings(env_runs, args.method, args.seed, i, probes),
        (run["curve"][i], run["curve"][i + 1]),
        "python benchmarks/table3_gap.py " + " ".join(sys.argv[1:]),
        probes,
        rerun,
    )
    out = args.out or RESULTS / f"table3_gap_{args.env.removesuffix('-v0')}_{args.method}_seed{args.seed}.md"
    out.write_text(text)
    print(text + f"wrote {out}")


if __name__ == "__main__":
    main()
