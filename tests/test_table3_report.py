"""benchmarks/table3/table3_report.py: the Section 4.2 ratio, the merged curves, the run totals, summary.json,
README."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from tests.benchmark_import import benchmark_module


def _readme():
    return benchmark_module("table3_readme")


def _report():
    return benchmark_module("table3_report")


def _run(method: str, steps: list[int], returns: list[float], seed: int = 0) -> dict:
    curve = [{"env_steps": s, "return": r} for s, r in zip(steps, returns, strict=True)]
    return {"method": method, "env_id": "X-v0", "seed": seed, "curve": curve}


# VIBMetaSAC's fixture curve crosses -40 between -60 at 200 and -39 at 400 env steps: interpolated in log steps
REACH_40 = round(200 * 2 ** (20 / 21))  # 387
RISING_REACH = round(10**9.5)  # MAML-TRPO's rising fixture crosses its asymptote -15 halfway from 1e9 (-20) to 1e10
BETTER_REACH = round(400 * 2 ** (24 / 29))  # the better VIBMetaSAC crosses -15 from -39 at 400 to -10 at 800


def _plateau_and_ours() -> tuple[dict, dict]:
    """A ProMP run with its asymptote -40 first reached at 1e4 env steps, and a VIBMetaSAC run reaching -40 at
    :data:`REACH_40` (and flat after it)."""
    baseline = _run("ProMP", [10**k for k in range(1, 7)], [-100, -60, -41, -40, -40, -40])
    return baseline, _run("VIBMetaSAC", [100, 200, 400, 800], [-90, -60, -39, -38])


def _write_runs(runs_dir: Path, *runs: dict) -> None:
    """Write ``runs`` of X-v0 as table3.py / pearl_curve.py name and fill them."""
    runs_dir.mkdir()
    meta = {"env_id": "X-v0", "command": "c", "machine": "m", "date": "d", "commit": "abc", "complete": False}
    for run in runs:
        (runs_dir / f"X_{run['method']}_seed0.json").write_text(json.dumps({**run, **meta}))


def test_report_ratio_is_baseline_steps_to_its_asymptote_over_ours_to_the_same_return(tmp_path):
    report = _report()
    steps = [10**k for k in range(1, 11)]
    baseline = _run("ProMP", steps, [-100, -80, -60, -50, -45, -41, -40, -40, -40, -40])  # plateau at -40 from 1e7
    ours = _plateau_and_ours()[1]
    family = report.family_results({"ProMP": [baseline], "VIBMetaSAC": [ours]})
    assert family["methods"]["ProMP"]["asymptotic_return"] == -40
    assert family["methods"]["ProMP"]["plateaued"]
    assert family["ratios"]["ProMP"] == {
        "ratio": 10**7 / REACH_40,
        "lower_bound": False,
        "vib_steps": REACH_40,
        "at_first_meta_test": False,
        "baseline_learned": True,
        "baseline_fell": False,
        "vib_trend": "plateaued",
    }

    rising = _run("MAML-TRPO", steps, [-100, -90, -80, -70, -60, -50, -40, -30, -20, -10])  # no plateau
    family = report.family_results({"MAML-TRPO": [rising], "VIBMetaSAC": [ours]})
    assert not family["methods"]["MAML-TRPO"]["plateaued"]
    assert family["ratios"]["MAML-TRPO"]["ratio"] is None  # ours never reaches -15
    better = _run("VIBMetaSAC", [100, 200, 400, 800], [-90, -60, -39, -10])
    ratio = report.family_results({"MAML-TRPO": [rising], "VIBMetaSAC": [better]})["ratios"]["MAML-TRPO"]
    assert ratio["ratio"] == RISING_REACH / BETTER_REACH and ratio["lower_bound"]  # the asymptote is not reached
    assert not ratio["at_first_meta_test"]
    low = _run("ProMP", steps, [-200, -180, -160, -150, -150, -150, -150, -150, -150, -150])  # below ours at once
    ratio = report.family_results({"ProMP": [low], "VIBMetaSAC": [ours]})["ratios"]["ProMP"]
    assert ratio["vib_steps"] == 100 and ratio["lower_bound"] and ratio["at_first_meta_test"]  # a starting level
    assert _readme().ratio_cell(ratio) == ">= 100.0 (at VIBMetaSAC's first meta-test)"
    flat = _run("RL2", steps, [-150, -160, -140, -150, -155, -150, -160, -145, -150, -152])  # noise, no rise
    unlearned = report.family_results({"RL2": [flat], "VIBMetaSAC": [ours]})
    assert not unlearned["methods"]["RL2"]["learned"] and unlearned["methods"]["RL2"]["steps_to_asymptote"] == 10
    ratio = unlearned["ratios"]["RL2"]
    assert ratio["ratio"] is None and ratio["vib_steps"] == 100  # not 10 / 100: where noise touches a flat curve
    assert _readme().ratio_cell(ratio) == "none: the baseline is not above its first meta-test yet"

    summary = tmp_path / "summary.json"
    summary.write_text('{"X-v0": {"VIBMetaSAC": {"kept": 1}, "times_vs_ProMP": 3}, "Y-v0": {"kept": 2}}')
    report.merge_summary(summary, "X-v0", family)
    merged = json.loads(summary.read_text())
    assert merged["Y-v0"] == {"kept": 2} and merged["X-v0"]["VIBMetaSAC"] == {"kept": 1}
    assert merged["X-v0"]["MAML-TRPO"]["asymptotic_return"] == -15
    assert "times_vs_MAML-TRPO" not in merged["X-v0"]
    # ProMP has no run here any more: its stale ratio goes, and the summary says why there is none
    assert "times_vs_ProMP" not in merged["X-v0"] and merged["X-v0"]["times_vs_ProMP_none"] == "no run yet"
    report.merge_summary(summary, "Z-v0", report.family_results({"ProMP": [low], "VIBMetaSAC": [ours]}))
    merged = json.loads(summary.read_text())
    # a bound at VIBMetaSAC's first meta-test is no learned crossing: no times_vs_ProMP, the reason instead
    assert "times_vs_ProMP" not in merged["Z-v0"] and "times_lower_bound" not in merged["Z-v0"]
    assert merged["Z-v0"]["times_vs_ProMP_none"].startswith("VIBMetaSAC's first meta-test (100 env steps)")
    assert merged["X-v0"]["times_vs_MAML-TRPO_none"] == "VIBMetaSAC does not reach it: its curve has plateaued below it"
    mixed = report.family_results({"ProMP": [baseline], "MAML-TRPO": [rising], "VIBMetaSAC": [better]})
    report.merge_summary(summary, "W-v0", mixed)  # one exact ratio beside one bound: the flag names the bound
    merged = json.loads(summary.read_text())["W-v0"]
    assert merged["times_vs_ProMP"] == 10**7 / REACH_40 and merged["times_vs_MAML-TRPO"] == RISING_REACH / BETTER_REACH
    assert merged["times_lower_bound"] and merged["times_lower_bound_for"] == ["MAML-TRPO"]


def test_plateau_check_is_not_fooled_by_the_meta_tests_of_resumed_segments():
    """A curve rising 10 per decade stays rising when segment ends add meta-tests close together near its end."""
    report = _report()
    steps = [10**k for k in range(1, 11)]
    returns = [-100.0 + 10 * k for k in range(10)]
    dense = [int(10**9.96), int(10**9.97), int(10**9.98), int(10**9.99)]  # four segment ends before 1e10
    curve = sorted([*zip(steps, returns, strict=True), *((s, -10 - 10 * (10 - math.log10(s))) for s in dense)])
    run = _run("MAML-TRPO", [s for s, _ in curve], [r for _, r in curve])
    record = report.family_results({"MAML-TRPO": [run]})["methods"]["MAML-TRPO"]
    assert not record["plateaued"]  # counted in points, its last 2 against the 2 before differ by 0.2 (< 5% of 90)
    check = record["plateau_check"]  # on the line: -23.5 over 1e8.2-1e9.1, -14.5 over 1e9.1-1e10
    assert check["last_tenth"] - check["tenth_before"] == pytest.approx(9.0, abs=0.3)
    assert check["tolerance"] == pytest.approx(0.05 * 89.95)
    assert record["asymptotic_return"] == pytest.approx(-10.05)
    flat_end = [*returns[:6], -40, -40, -40, -40]  # rises to -40 by 1e7, then flat
    record = report.family_results({"ProMP": [_run("ProMP", steps, flat_end)]})["methods"]["ProMP"]
    assert record["plateaued"] and record["asymptotic_return"] == -40


def test_a_curve_that_fell_in_its_last_tenth_is_neither_plateaued_nor_given_a_ratio(tmp_path):
    """ProMP on Walker2dParams held ~350 for 28M steps, then collapsed to ~200: the mean of its last points (274.6)
    is no asymptote, and the old check, which asked only that the last tenth is not above the tenth before, read it
    as a plateau and gave an "exact" ratio. A fall beyond the tolerance is its own verdict, with no ratio."""
    report = _report()
    steps = [10**k for k in range(1, 11)]
    collapsed = _run("ProMP", steps, [-100, -80, -60, -45, -40, -40, -40, -40, -65, -70])
    ours = _plateau_and_ours()[1]  # crosses the last points' -67.5 from -90 at 100 to -60 at 200: at 100 * 2^0.75
    family = report.family_results({"ProMP": [collapsed], "VIBMetaSAC": [ours]})
    record = family["methods"]["ProMP"]
    assert record["trend"] == "fell" and not record["plateaued"]
    check = record["plateau_check"]
    assert check["last_tenth"] - check["tenth_before"] < -check["tolerance"]
    ratio = family["ratios"]["ProMP"]
    assert ratio["ratio"] is None and ratio["baseline_fell"] and ratio["vib_steps"] == round(100 * 2**0.75)
    cell = "none: the baseline fell in its last tenth (its last points are no asymptote)"
    assert _readme().ratio_cell(ratio) == cell
    assert _readme().ratio_kind(ratio) == "none"
    row = _readme().readme_table({"X-v0": family}).splitlines()[2]
    assert f"| {cell} (-67.5 asymptote at 10000.00M, 1 seed, fell in its last tenth) |" in row
    summary = tmp_path / "summary.json"
    summary.write_text('{"X-v0": {"times_vs_ProMP": 46.8, "times_lower_bound": true}}')
    report.merge_summary(summary, "X-v0", family)
    merged = json.loads(summary.read_text())["X-v0"]
    assert merged["ProMP"]["trend"] == "fell" and not merged["ProMP"]["plateaued"]
    assert "times_vs_ProMP" not in merged and "times_lower_bound" not in merged  # the stale ratio is dropped
    # a dip within the tolerance (5% of the rise of 60) is still a plateau
    dipped = _run("ProMP", steps, [-100, -80, -60, -45, -40, -40, -40, -40, -41, -42])
    record = report.family_results({"ProMP": [dipped]})["methods"]["ProMP"]
    assert record["trend"] == "plateaued" and record["plateaued"]
    # VIBMetaSAC's own curve falling, short of a baseline's asymptote, is said so
    rising = _run("MAML-TRPO", steps, [-100 + 10 * k for k in range(10)])  # asymptote -15
    fallen = _run("VIBMetaSAC", [100, 200, 400, 800, 1600, 3200], [-90, -60, -40, -39, -60, -65])
    family = report.family_results({"MAML-TRPO": [rising], "VIBMetaSAC": [fallen]})
    assert family["methods"]["VIBMetaSAC"]["trend"] == "fell"
    assert _readme().ratio_cell(family["ratios"]["MAML-TRPO"]) == (
        "VIBMetaSAC does not reach it: its curve fell in its last tenth"
    )


def test_a_missing_ratio_says_whether_vibmetasacs_curve_has_plateaued_below_the_baseline():
    """Where VIBMetaSAC never reaches a baseline's asymptote, the same plateau check on its own curve says whether
    it has levelled off below it (no ratio to expect) or is still rising (a run longer may give one)."""
    report = _report()
    rising = _run("MAML-TRPO", [10**k for k in range(1, 11)], [-100 + 10 * k for k in range(10)])  # asymptote -15
    flat = _run("VIBMetaSAC", [100, 200, 400, 800], [-90, -60, -39, -38])
    climbing = _run("VIBMetaSAC", [100, 200, 400, 800], [-90, -60, -39, -20])
    cases = (
        (flat, True, "VIBMetaSAC does not reach it: its curve has plateaued below it", "plateaued"),
        (climbing, False, "VIBMetaSAC does not reach it yet: its curve is still rising", "still rising"),
    )
    for ours, plateaued, cell, reading in cases:
        family = report.family_results({"MAML-TRPO": [rising], "VIBMetaSAC": [ours]})
        assert family["methods"]["VIBMetaSAC"]["plateaued"] is plateaued
        ratio = family["ratios"]["MAML-TRPO"]
        assert ratio["ratio"] is None and (ratio["vib_trend"] == "plateaued") is plateaued
        assert _readme().ratio_cell(ratio) == cell
        last = ours["curve"][-1]["return"]
        assert f"| X-v0 | {last:.1f} at 0.00M, 1 seed, {reading} | {cell} (" in _readme().readme_table({"X-v0": family})
        assert f"No ratio: X MAML-TRPO ({cell})." in _readme().ratio_kinds({"X-v0": family})
    check = report.family_results({"VIBMetaSAC": [climbing]})["methods"]["VIBMetaSAC"]["plateau_check"]
    assert check["last_tenth"] - check["tenth_before"] > check["tolerance"] == pytest.approx(0.05 * 60.5)


def test_report_reads_the_ratio_from_both_of_vibmetasacs_meta_test_readings(tmp_path, monkeypatch):
    """PEARL's protocol (``return``) gives the headline ratio; the Algorithm 2 curve its own, beside it."""
    report = _report()
    baseline, ours = _plateau_and_ours()
    for point, algorithm2 in zip(ours["curve"], [-95, -70, -50, -40], strict=True):
        point["algorithm2_return"] = algorithm2
    family = report.family_results({"ProMP": [baseline], "VIBMetaSAC": [ours]})
    assert family["ratios"]["ProMP"]["vib_steps"] == REACH_40
    assert family["ratios_algorithm2"]["ProMP"] == {
        "ratio": 10**4 / 800,
        "lower_bound": False,
        "vib_steps": 800,
        "at_first_meta_test": False,
        "baseline_learned": True,
        "baseline_fell": False,
        "vib_trend": "rising",  # the Algorithm 2 curve, which rises to the end
    }
    without = _run("VIBMetaSAC", [100, 200], [-90, -30])  # an older run, PEARL's protocol only
    assert report.family_results({"ProMP": [baseline], "VIBMetaSAC": [without]})["ratios_algorithm2"] == {}

    runs_dir, out = tmp_path / "runs", tmp_path / "out"
    _write_runs(runs_dir, baseline, ours)
    monkeypatch.setattr(sys, "argv", ["table3_report.py", "--runs-dir", str(runs_dir), "--out", str(out)])
    report.main()
    table = (out / "table3.md").read_text()
    assert "| X-v0 | ProMP | 1 | 1,000,000 | -40.0 | 10,000 | yes | 387 | 25.8 | 800, 12.5 |" in table
    assert "| X-v0 | ProMP | -40.0 | -40.0 | 0.0 | 3.0 |" in table  # its plateau check: flat, 5% of a rise of 60


def test_report_writes_a_row_and_a_figure_for_a_family_with_vibmetasac_runs_only(tmp_path, monkeypatch):
    """Partial data: a finished seed beside one still running (a shorter curve), and a family with one point."""
    report = _report()
    runs_dir, out = tmp_path / "runs", tmp_path / "out"
    runs_dir.mkdir()
    meta = {
        "command": "python benchmarks/adaptation/pearl_curve.py",
        "machine": "test",
        "date": "today",
        "commit": "abc",
    }
    runs = {
        "Walker2dVel_VIBMetaSAC_seed0.json": _run("VIBMetaSAC", [800, 10800, 40800], [-300, -200, -100], seed=0),
        "Walker2dVel_VIBMetaSAC_seed1.json": _run("VIBMetaSAC", [800, 10800], [-280, -220], seed=1),
        "AntFwdBack_VIBMetaSAC_seed0.json": _run("VIBMetaSAC", [800], [-50], seed=0),
    }
    for name, run in runs.items():
        run.update(meta, env_id=name.split("_")[0] + "-v0", complete=False)
        (runs_dir / name).write_text(json.dumps(run))
    monkeypatch.setattr(sys, "argv", ["table3_report.py", "--runs-dir", str(runs_dir), "--out", str(out)])
    report.main()
    table = (out / "table3.md").read_text()
    assert "| Walker2dVel-v0 | VIBMetaSAC | 1 | 40,800 |" in table  # seed 1, short of seed 0's steps, left out
    assert "Left out of VIBMetaSAC's curve until they reach 500,000 env steps: Walker2dVel seed 1 (10,800" in table
    assert "| AntFwdBack-v0 | VIBMetaSAC | 1 | 800 |" in table
    assert "| HumanoidDir-v0 | no runs yet |" in table
    assert (out / "table3_Walker2dVel.png").stat().st_size > 0 and (out / "table3_AntFwdBack.png").exists()
    # the paper's figures: Walker2dVel in figure 3 (a), AntFwdBack in 4 (a), figure 5's panels empty
    assert all((out / f"figure{n}.png").stat().st_size > 0 for n in (3, 4, 5))
    assert report.PAPER_FIGURES["figure3"] == ("Walker2dVel-v0", "HalfCheetahVel-v0")
    summary = json.loads((out / "summary.json").read_text())  # no baseline: only the reasons there is no ratio
    assert summary["Walker2dVel-v0"] == {f"times_vs_{m}_none": "no run yet" for m in ("MAML-TRPO", "ProMP", "RL2")}
    curve = report.family_results({"VIBMetaSAC": [runs["Walker2dVel_VIBMetaSAC_seed0.json"]]})
    assert curve["ratios"] == {} and curve["methods"]["VIBMetaSAC"]["curve"][-1]["return"] == -100


def test_report_sums_a_runs_segments():
    report = _report()
    segment = {"budget_minutes": 120, "wall_s": 7000.0, "iterations_end": 90, "env_steps_end": 7_200_000}
    run = {"curve": [{"env_steps": 7_100_000, "wall_s": 1.0}], "segments": [segment, {**segment, "wall_s": 100.5}]}
    totals = report.run_totals(run)
    assert totals == {"segments": 2, "budget_minutes": 240, "iterations": 90, "env_steps": 7_200_000, "wall_s": 7100.5}
    legacy = {"config": {"budget_minutes": 34}, "curve": [{"env_steps": 5, "iterations": 2, "wall_s": 9.0}]}
    assert report.run_totals(legacy) == {
        "segments": 1,
        "budget_minutes": 34,
        "iterations": 2,
        "env_steps": 5,
        "wall_s": 9.0,
    }
    # a resumed pearl_curve.py run: its segments count env steps only; its points count updates
    vib = {"env_steps_start": 0, "env_steps_end": 362_000, "budget_minutes": 140, "wall_s": 8000.0, "commit": "ab12"}
    resumed = {"curve": [{"env_steps": 500_000, "updates": 184_000}], "segments": [vib, {**vib, "wall_s": 4000.0}]}
    assert report.run_totals(resumed)["iterations"] == 184_000
    assert report.segment_rates(resumed) == "45, — (ab12); 90, — (ab12)"


def test_report_gives_each_segments_rate_with_its_commit():
    report = _report()
    first = {"env_steps_start": 0, "env_steps_end": 26_000, "iterations_start": 0, "iterations_end": 13}
    second = {"env_steps_start": 26_000, "env_steps_end": 506_000, "iterations_start": 13, "iterations_end": 13}
    run = {
        "segments": [
            {**first, "wall_s": 2000.0, "commit": "fd1f894e44f2"},
            {**second, "wall_s": 4800.0, "commit": "f582975aaaa"},
        ]
    }
    assert report.segment_rates(run) == "13, 153.8 (fd1f894); 100, — (f582975)"
    assert report.segment_rates({"curve": []}) == "—"


def test_readme_table_is_the_reports_and_the_text_around_it_is_kept(tmp_path, monkeypatch):
    report = _report()
    runs_dir, out = tmp_path / "runs", tmp_path / "out"
    _write_runs(runs_dir, *_plateau_and_ours())
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{_readme().README_BEGIN}\n| stale | table |\n{_readme().README_END}\nafter\n")
    argv = ["table3_report.py", "--runs-dir", str(runs_dir), "--out", str(out), "--readme", str(readme)]
    monkeypatch.setattr(sys, "argv", argv)
    report.main()
    text = readme.read_text()
    assert text.startswith(f"intro\n{_readme().README_BEGIN}\n| family |")
    assert text.endswith(f"{_readme().README_END}\nafter\n")
    assert "stale" not in text
    # one row per family, as the paper's Table 3: ProMP's ratio 1e4 / 387 as table3.md, the other baselines not run
    row = "| X-v0 | -38.0 at 0.00M, 1 seed, plateaued | no run yet | 25.8 (-40.0 asymptote at 1.00M, 1 seed, plateaued)"
    assert row + " | no run yet |  |" in text
    assert f"\n\nExact ratios (the baseline plateaued): X ProMP (25.8).\n\n{_readme().README_END}" in text
    report.main()
    assert readme.read_text() == text  # rewriting it changes nothing

    readme.write_text("a README without the markers\n")
    (out / "table3.md").unlink()
    with pytest.raises(SystemExit, match="add them where the table goes"):
        report.main()
    assert readme.read_text() == "a README without the markers\n" and not (out / "table3.md").exists()


def test_ratio_kinds_group_exact_learned_first_and_missing_ratios():

    def ratio(value, lower=False, first=False, learned=True):
        return {"ratio": value, "lower_bound": lower, "at_first_meta_test": first, "baseline_learned": learned}

    records = {
        "MAML-TRPO": ratio(25.0),
        "ProMP": ratio(68.0, lower=True),
        "RL2": ratio(None, learned=False),
        "ProMP-first": ratio(7.9, lower=True, first=True),
    }
    assert [_readme().ratio_kind(r) for r in records.values()] == ["exact", "learned", "none", "first"]
    text = _readme().ratio_kinds({"X-v0": {"ratios": records}})
    assert text.startswith("Exact ratios (the baseline plateaued): X MAML-TRPO (25.0). Lower bounds (the baseline")
    assert "reach: X ProMP (>= 68.0). Lower bounds at VIBMetaSAC's first meta-test" in text
    assert text.endswith(
        "): X ProMP-first (>= 7.9). No ratio: X RL2 (none: the baseline is not above its first meta-test yet)."
    )


def test_ratio_kinds_set_each_learned_ratio_beside_the_papers_value_and_name_those_past_it():

    def ratio(value, lower=True, first=False):
        return {"ratio": value, "lower_bound": lower, "at_first_meta_test": first, "baseline_learned": True}

    families = {
        "HalfCheetahVel-v0": {"ratios": {"MAML-TRPO": ratio(220.0), "RL2": ratio(137.8)}},
        "Walker2dParams-v0": {"ratios": {"MAML-TRPO": ratio(340.1), "ProMP": ratio(250.0, first=True)}},
    }
    text = _readme().ratio_kinds(families)
    assert "HalfCheetahVel MAML-TRPO (>= 220.0; paper ≈4000); HalfCheetahVel RL2 (>= 137.8);" in text  # no RL2 value
    assert "Walker2dParams MAML-TRPO (>= 340.1; paper ≈200)." in text
    assert "Walker2dParams ProMP (>= 250.0)." in text  # a bound at VIBMetaSAC's first meta-test is set beside none
    assert text.endswith("At or past the paper's value: Walker2dParams MAML-TRPO (>= 340.1 against ≈200).")
    families["Walker2dParams-v0"]["ratios"]["MAML-TRPO"] = ratio(199.0)
    assert _readme().ratio_kinds(families).endswith("None at or past the paper's value yet.")


def test_algorithm2_reading_names_the_ratios_that_differ_on_vibmetasacs_algorithm2_curve():

    def ratio(value):
        return {"ratio": value, "lower_bound": True, "at_first_meta_test": False, "baseline_learned": True}

    family = {
        "ratios": {"MAML-TRPO": ratio(220.0), "RL2": ratio(137.8)},
        "ratios_algorithm2": {"MAML-TRPO": ratio(220.0), "RL2": ratio(110.2)},
    }
    same = "Read from VIBMetaSAC's Algorithm 2 curve (the paper's meta-test, table3.md), every ratio is the same"
    assert _readme().algorithm2_reading({"X-v0": family}) == same + " but: X RL2 (>= 110.2)."
    family["ratios_algorithm2"]["RL2"] = ratio(137.8)
    assert _readme().algorithm2_reading({"X-v0": family}) == same + "."
    del family["ratios_algorithm2"]["RL2"]  # a VIBMetaSAC run without the Algorithm 2 reading
    assert _readme().algorithm2_reading({"X-v0": family}) == same + " but: X RL2 (no Algorithm 2 reading)."
    assert _readme().algorithm2_reading({"X-v0": {"ratios": {}, "ratios_algorithm2": {}}}) == ""


def test_the_report_keeps_to_the_schedule_and_drops_probes_unless_asked(tmp_path):
    analysis = benchmark_module("table3_analysis")
    run = _run("ProMP", [10**k for k in range(1, 8)], [-100, -70, -50, -42, -40, -40, -41])
    probes = [(2 * 10**6, -40.0), (3 * 10**6, -41.0)]
    run["curve"] = sorted(
        [*run["curve"], *({"probe": True, "env_steps": s, "return": r} for s, r in probes)],
        key=lambda p: p["env_steps"],
    )
    _write_runs(tmp_path / "runs", run)
    assert len(analysis.load_runs([tmp_path / "runs"])["X-v0"]["ProMP"][0]["curve"]) == 7
    assert len(analysis.load_runs([tmp_path / "runs"], probes=True)["X-v0"]["ProMP"][0]["curve"]) == 9


def test_a_run_whose_segment_is_still_running_is_left_out_until_the_segment_ends(tmp_path):
    """A seed half-way through its segment would cut the mean over seeds short at its last meta-test."""
    analysis = benchmark_module("table3_analysis")
    closed = _run("ProMP", [10, 100], [-100.0, -50.0])
    closed["segments"] = [{"stopped_by": "budget"}, {"stopped_by": "plateaued"}]
    running = _run("MAML-TRPO", [10], [-100.0])
    running["segments"] = [{"stopped_by": "budget"}, {"stopped_by": None}]  # what table3.py writes while it runs
    older = _run("RL2", [10], [-90.0])  # a run from before segments were recorded
    _write_runs(tmp_path / "runs", closed, running, older)
    left_out: list[str] = []
    runs = analysis.load_runs([tmp_path / "runs"], left_out=left_out)
    assert sorted(runs["X-v0"]) == ["ProMP", "RL2"] and left_out == ["X_MAML-TRPO_seed0.json"]
    running["segments"][-1]["stopped_by"] = "budget"  # the segment ends: the run joins
    (tmp_path / "runs" / "X_MAML-TRPO_seed0.json").write_text(json.dumps({**running, "env_id": "X-v0"}))
    assert "MAML-TRPO" in analysis.load_runs([tmp_path / "runs"])["X-v0"]
    assert analysis.in_progress({"segments": [{}]}) and not analysis.in_progress({})  # pearl_curve.py: key absent


def test_a_vibmetasac_seed_stopped_early_joins_its_curve_only_once_it_reaches_500k():
    """A seed in its first segment (70k) would cut VIBMetaSAC's merged curve, and every ratio read from it, to 70k."""
    report = _report()
    steps = [800, 40_000, 70_000, 200_000, 500_000]
    full = [_run("VIBMetaSAC", steps, [-90.0, -60.0, -50.0, -40.0, -35.0], seed=s) for s in (0, 1)]
    early = _run("VIBMetaSAC", steps[:3], [-95.0, -70.0, -65.0], seed=2)
    baseline = _run("ProMP", [10**k for k in range(3, 8)], [-100.0, -70.0, -45.0, -38.0, -38.0])
    alone = report.family_results({"ProMP": [baseline], "VIBMetaSAC": full})
    family = report.family_results({"ProMP": [baseline], "VIBMetaSAC": [*full, early]})
    ours = family["methods"]["VIBMetaSAC"]
    assert ours["seeds"] == [0, 1] and ours["meta_train_env_steps"] == 500_000
    assert family["ratios"]["ProMP"] == alone["ratios"]["ProMP"] and family["ratios"]["ProMP"]["ratio"] is not None
    early["curve"] += [{"env_steps": s, "return": r} for s, r in [(200_000, -45.0), (500_000, -36.0)]]
    assert report.family_results({"VIBMetaSAC": [*full, early]})["methods"]["VIBMetaSAC"]["seeds"] == [0, 1, 2]
    assert report.table3_analysis.full_seeds([early]) == [0]  # where no seed reached 500k, the longest stands


def test_segment_end_meta_tests_stay_out_of_the_asymptote_window_but_on_the_curve():
    """Three segment ends at a dip near the run's end would make up the whole 2-point window; the asymptote reads
    the schedule's last points (-40), the plotted curve keeps every meta-test."""
    report = _report()
    steps = [10**k for k in range(1, 11)]
    run = _run("ProMP", steps, [-100, -80, -60, -50, -45, -41, -40, -40, -40, -40])
    ends = [{"env_steps": s, "return": -60.0, "segment_end": True} for s in (int(10**9.2), int(10**9.5), int(10**9.8))]
    run["curve"] = sorted([*run["curve"], *ends], key=lambda p: p["env_steps"])
    record = report.family_results({"ProMP": [run]})["methods"]["ProMP"]
    assert record["asymptotic_return"] == -40 and record["steps_to_asymptote"] == 10**7
    assert len(record["curve"]) == 13
    assert [p["env_steps"] for p in report.table3_analysis.scheduled_points(run["curve"])] == steps


def test_the_paper_batch_run_is_compared_with_the_same_seed_at_ours_at_the_same_env_steps():
    report = _report()
    steps = [10**5, 10**6, 10**7]
    ours = _run("ProMP", steps, [-280, -200, -120])
    paper = _run("ProMP", [2 * 10**5, 2 * 10**6, 2 * 10**7], [-280, -220, -100])
    for run, batch in ((ours, (20, 10)), (paper, (40, 20))):
        run.update(env_id="X-v0", command="c", config={"meta_batch": batch[0], "episodes_per_task": batch[1]})
    lines = report.batch_comparison(ours, paper)
    assert lines[0] == "## The meta-batch: X-v0 ProMP seed 0 at ProMP's batch against ours"
    assert "| 1,000,000 | -200.0 | -238.1 |" in lines  # -280 -> -220 over 2e5 -> 2e6: log10(5) = 0.70 of the way
    assert "| 20,000,000 | — | -100.0 |" in lines  # ours stopped at 1e7
    assert any(line.startswith("| asymptote (40 x 20) | -160.0 at") for line in lines)  # its last 2 points


def test_a_still_rising_baseline_whose_last_three_meta_tests_fall_says_so():
    report = _report()
    assert _readme().last_three_fall([{"return": r} for r in (-50, -40, -45, -48)])
    assert not _readme().last_three_fall([{"return": r} for r in (-50, -45, -40, -42)])
    steps = [*(10**k for k in range(1, 11)), 12 * 10**9, 14 * 10**9]  # a jump at 1e9, then three small falls
    rising = _run("MAML-TRPO", steps, [-100, -95, -90, -85, -80, -75, -70, -65, -20, -21, -22, -23])
    family = report.family_results({"MAML-TRPO": [rising]})
    assert family["methods"]["MAML-TRPO"]["trend"] == "rising"
    assert "not plateaued, but its last three meta-tests fall" in _readme().readme_table({"X-v0": family})
