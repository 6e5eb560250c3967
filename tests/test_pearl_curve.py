"""The Table 3 meta-training configs (benchmarks/adaptation/meta_configs.py) and the curve script that runs them."""

from __future__ import annotations

import json
from types import ModuleType

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_vib import MultiTaskVecEnv
from sb3_vib.envs.presets import get_preset
from tests.benchmark_import import benchmark_module
from tests.conftest import tiny_model

NEW_FAMILIES = ["Walker2dVel-v0", "AntFwdBack-v0", "Walker2dParams-v0", "AntParams-v0", "HumanoidDir-v0"]
# one short iteration: 30-step episodes (30 x 10 >= the largest context batch, 256), 2 updates
TINY_SCHEDULE = {
    "max_episode_steps": 30,
    "initial_steps_per_task": 30,
    "prior_steps": 30,
    "posterior_steps": 30,
    "gradient_steps": 2,
}


def _benchmark(name: str) -> ModuleType:
    return benchmark_module(name)


def _updates_per_env_step(kwargs: dict) -> float:
    steps = kwargs["prior_steps"] + kwargs.get("posterior_context_steps", 0) + kwargs["posterior_steps"]
    return kwargs["gradient_steps"] / (kwargs["tasks_per_iteration"] * steps)


@pytest.mark.parametrize("env_id", ["HalfCheetahVel-v0", *NEW_FAMILIES])
def test_config_keeps_pearls_task_split_context_and_updates_per_env_step(env_id):
    kwargs = _benchmark("meta_configs").meta_config(env_id)["meta_kwargs"]
    pearl = get_preset(env_id)
    for key in ("n_train_tasks", "use_next_obs_in_context", "reward_scale", "kl_weight", "tasks_per_iteration"):
        assert kwargs[key] == pearl[key], key
    assert kwargs["meta_batch_size"] <= kwargs["n_train_tasks"]
    # Walker2dVel takes cheetah-vel's schedule (PEARL has no walker-vel; the preset borrows walker-rand-params')
    reference = get_preset("HalfCheetahVel-v0") if env_id == "Walker2dVel-v0" else pearl
    assert _updates_per_env_step(kwargs) == pytest.approx(_updates_per_env_step(reference))
    assert kwargs["context_batch_size"] == reference["context_batch_size"]


def test_committed_headline_runs_are_the_current_family_configs():
    """summary.json, Table 3 and the curve reports read benchmarks/results/table3_runs: each VIBMetaSAC run there
    must have run its family's meta_configs entry (HalfCheetahVel's at PEARL's lr 3e-4), up to the updates a run's
    ``--gradient-steps`` names, so that the config a user reruns is the one the headline numbers measured."""
    configs, report = _benchmark("meta_configs"), _benchmark("pearl_curve_report")
    runs = [run for env_id in configs.META_CONFIGS for run in report.load_runs(env_id)]  # what the reports read
    assert len(runs) >= 3
    for run in runs:
        kwargs = configs.meta_config(run["env_id"])["meta_kwargs"]
        differ = {k for k, v in kwargs.items() if run["config"].get(k) != v}
        allowed = {"gradient_steps"} if "--gradient-steps" in run["command"] else set()
        assert differ <= allowed, (run["env_id"], run["seed"], differ)
    assert configs.meta_config("HalfCheetahVel-v0")["meta_kwargs"]["learning_rate"] == 3e-4


def test_antfwdback_trains_on_both_directions_and_tests_each_four_times():
    cfg = _benchmark("meta_configs").meta_config("AntFwdBack-v0")
    kwargs = cfg["meta_kwargs"]
    env = MultiTaskVecEnv(make_vec_env("AntFwdBack-v0"), kwargs["n_train_tasks"], kwargs["n_test_tasks"], 0)
    assert [t["direction"] for t in env.train_tasks] == [1.0, -1.0]
    assert sorted(t["direction"] for t in env.test_tasks) == [-1.0] * 4 + [1.0] * 4
    assert cfg["n_eval_envs"] == len(env.test_tasks)  # one meta-test chunk, no idle sub-env


def test_unknown_family_names_those_with_a_config():
    with pytest.raises(KeyError, match=r"configs exist for .*AntFwdBack-v0"):
        _benchmark("meta_configs").meta_config("AntGoal-v0")


@pytest.mark.slow
@pytest.mark.parametrize("env_id", NEW_FAMILIES)
def test_pearl_curve_runs_an_iteration_of_the_family_config(env_id, tmp_path):
    """Builds the config's model (its nets, batches, split, buffer), collects, trains and meta-tests."""
    pearl_curve = _benchmark("pearl_curve")
    kwargs = _benchmark("meta_configs").meta_config(env_id)["meta_kwargs"]
    first = kwargs["n_train_tasks"] * TINY_SCHEDULE["initial_steps_per_task"]
    budget = first + kwargs["tasks_per_iteration"] * 60  # the initial collection and one iteration
    overrides = {**TINY_SCHEDULE, "n_test_tasks": min(kwargs["n_test_tasks"], 8)}
    argv = ["--env", env_id, "--env-steps", str(budget), "--eval-every", "10000", "--budget-minutes", "5"]
    argv += ["--meta-kwargs", json.dumps(overrides), "--runs-dir", str(tmp_path), "--models", str(tmp_path)]
    pearl_curve.main(argv)
    record = json.loads(next(tmp_path.glob("*_VIBMetaSAC_seed0.json")).read_text())
    assert record["env_id"] == env_id and record["complete"]
    assert record["config"]["policy_kwargs"] == kwargs["policy_kwargs"]
    assert record["config"]["meta_batch_size"] == kwargs["meta_batch_size"]
    assert record["train"]["updates"] >= 2 and record["train"]["env_steps"] >= budget
    steps = [p["env_steps"] for p in record["curve"]]
    assert steps[0] >= first and steps[-1] == record["train"]["env_steps"]
    assert all(np.isfinite([p["return"], p["algorithm2_return"]]).all() for p in record["curve"])
    assert (tmp_path / f"vibmeta_{env_id}_seed0.zip").exists()


@pytest.mark.slow
def test_pearl_config_is_the_family_preset_for_a_bigger_machine_and_its_run_reports(tmp_path):
    """``--config pearl``: PEARL's preset (VIBMetaSAC's default nets and batches), recorded as such, and the curve
    report renders a run whose config leaves keys to VIBMetaSAC's defaults."""
    configs = _benchmark("meta_configs")
    pearl = configs.pearl_config("HumanoidDir-v0")
    preset = get_preset("HumanoidDir-v0")
    assert pearl["meta_kwargs"] == {k: v for k, v in preset.items() if k != "n_timesteps"}
    assert pearl["n_envs"] == configs.meta_config("HumanoidDir-v0")["n_envs"]
    overrides = {**TINY_SCHEDULE, "n_test_tasks": 5, "buffer_size": 200}
    cheetah = get_preset("HalfCheetahVel-v0")  # the initial collection on PEARL's train tasks and one iteration
    budget = cheetah["n_train_tasks"] * TINY_SCHEDULE["initial_steps_per_task"] + cheetah["tasks_per_iteration"] * 60
    argv = ["--env", "HalfCheetahVel-v0", "--config", "pearl", "--env-steps", str(budget), "--eval-every", "10000"]
    argv += ["--meta-kwargs", json.dumps(overrides), "--runs-dir", str(tmp_path), "--models", str(tmp_path)]
    _benchmark("pearl_curve").main(argv)
    record = json.loads(next(tmp_path.glob("*_VIBMetaSAC_seed0.json")).read_text())
    assert record["config"]["config_name"] == "pearl" and record["config"]["device"] == "cpu"
    assert record["config"]["meta_batch_size"] == cheetah["meta_batch_size"]
    assert "policy_kwargs" not in record["config"] and record["complete"]
    report = _benchmark("pearl_curve_report")
    steps, pearl_curve = report.seed_curves([record], "return")
    text = report.markdown(
        "HalfCheetahVel-v0", [record], steps, pearl_curve, report.seed_curves([record], "algorithm2_return")[1]
    )
    assert "Config (PEARL's preset for HalfCheetahVel-v0): nets default" in text and "batch default" in text


def _run(seed: int, returns: list[float], **config) -> dict:
    curve = [{"env_steps": 40_000 * (i + 1), "return": r} for i, r in enumerate(returns)]
    return {"seed": seed, "env_id": "HalfCheetahVel-v0", "config": {"learning_rate": 1e-3, **config}, "curve": curve}


def test_variant_report_pairs_the_default_configs_seeds_at_shared_steps():
    report = _benchmark("pearl_curve_report")
    base = [_run(0, [-100.0, -60.0]), _run(1, [-90.0, -50.0]), _run(2, [-80.0, -40.0])]
    variant = [_run(1, [-95.0, -45.0, -30.0], learning_rate=3e-4), _run(0, [-110.0, -50.0, -35.0], learning_rate=3e-4)]
    lines = report.comparison(variant, base)
    assert "learning_rate 0.001 -> 0.0003" in lines[0]
    rows = [line for line in lines if line.startswith("| 80000 |")]
    # variant seeds 1 and 0 against the same seeds of the default (-50, -60): +5 and +10, listed by seed;
    # 120k: no default run there
    assert rows == ["| 80000 | -47.5 ± 2.5 (2) | -50.0 ± 8.2 (3) | -55.0 | +7.5 (seed 0 +10.0, seed 1 +5.0) |"]
    assert not any(line.startswith("| 120000 |") for line in lines)


def test_a_variants_report_keeps_its_whole_name():
    report = _benchmark("pearl_curve_report")
    md, png = report.report_paths("Walker2dVel-v0", "w2v_lr3e-4_u0.4")
    assert (md.name, png.name) == (
        "pearl_curve_Walker2dVel_w2v_lr3e-4_u0.4.md",
        "pearl_curve_Walker2dVel_w2v_lr3e-4_u0.4.png",
    )
    assert report.report_paths("Walker2dVel-v0")[0].name == "pearl_curve_Walker2dVel.md"


@pytest.mark.slow
def test_a_run_in_segments_continues_from_its_checkpoints_as_the_uninterrupted_run(tmp_path):
    """A budget stop (here at the first iteration boundary), a segment that ends at its env steps and one that
    extends them give the curve of one uninterrupted run: exact resumes, the budget stop's point dropped."""
    pearl_curve = _benchmark("pearl_curve")
    tasks = get_preset("HalfCheetahVel-v0")["n_train_tasks"]
    first = tasks * TINY_SCHEDULE["initial_steps_per_task"]
    iteration = 5 * (TINY_SCHEDULE["prior_steps"] + TINY_SCHEDULE["posterior_steps"])
    overrides = json.dumps({**TINY_SCHEDULE, "n_test_tasks": 4, "buffer_size": 200})

    def run(folder: str, env_steps: int, *extra: str) -> dict:
        runs = tmp_path / folder
        argv = ["--env", "HalfCheetahVel-v0", "--env-steps", str(env_steps), "--eval-every", str(2 * iteration)]
        argv += ["--meta-kwargs", overrides, "--runs-dir", str(runs), "--models", str(runs)]
        pearl_curve.main([*argv, *extra])
        return json.loads((runs / "HalfCheetahVel_VIBMetaSAC_seed0.json").read_text())

    straight = run("straight", first + 3 * iteration)
    stopped = run("segments", first + 3 * iteration, "--budget-minutes", "0")
    assert not stopped["complete"] and stopped["curve"][-1]["segment_end"]
    # the checkpoint lives beside its run's JSON: another --runs-dir (a config variant) has its own
    assert list((tmp_path / "segments" / "checkpoints" / "HalfCheetahVel_VIBMetaSAC_seed0").glob("*.zip"))
    run("segments", first + iteration, "--resume")
    segmented = run("segments", first + 3 * iteration, "--resume")

    assert [s["stopped_by"] for s in segmented["segments"]] == ["budget", "env_steps", "env_steps"]
    assert [s["env_steps_start"] for s in segmented["segments"]] == [0, 0, first + iteration]
    assert segmented["complete"] and not any(p.get("segment_end") for p in segmented["curve"])
    steps = [p["env_steps"] for p in straight["curve"]]
    assert steps == [p["env_steps"] for p in segmented["curve"]] and steps[-1] == first + 3 * iteration
    for key in ("updates", "return", "algorithm2_return"):
        assert [p[key] for p in segmented["curve"]] == pytest.approx([p[key] for p in straight["curve"]]), key

    with pytest.raises(SystemExit, match=r"This run exists.*--resume"):
        run("segments", first + 3 * iteration)
    with pytest.raises(SystemExit, match=r"Cannot resume .*gradient_steps: run 2, given 3"):
        run("segments", first + 4 * iteration, "--resume", "--gradient-steps", "3")


def test_the_target_is_judged_on_three_seeds_only(monkeypatch):
    report = _benchmark("pearl_curve_report")
    monkeypatch.setitem(report.TARGETS, "HalfCheetahVel-v0", (80_000, -45.0))
    config = {
        "meta_batch_size": 8,
        "gradient_steps": 800,
        "tasks_per_iteration": 5,
        "prior_steps": 200,
        "posterior_steps": 200,
        "initial_steps_per_task": 400,
        "n_test_tasks": 30,
    }
    meta = {
        "command": "python benchmarks/adaptation/pearl_curve.py",
        "commit": "abc",
        "date": "today",
        "machine": "here",
    }
    runs = []
    for seed in range(3):
        run = {**_run(seed, [-100.0, -40.0], **config), **meta, "complete": True}
        for p in run["curve"]:
            p.update(updates=1, algorithm2_return=p["return"], algorithm2_curve=[0, -50], algorithm2_curve_ci95=[0, 1])
        runs.append(run)

    def verdict(runs: list[dict]) -> str:
        steps, pearl = report.seed_curves(runs, "return")
        algorithm2 = report.seed_curves(runs, "algorithm2_return")[1]
        text = report.markdown("HalfCheetahVel-v0", runs, steps, pearl, algorithm2)
        return next(line for line in text.splitlines() if line.startswith("Target"))

    assert "protocol: reached at 80000 env steps (3 seed(s)" in verdict(runs)
    assert "protocol: not judged yet (2 of 3 seeds at 80000; the mean so far: reached at 80000" in verdict(runs[:2])
    runs[2]["curve"] = runs[2]["curve"][:1]  # a third seed stopped at 40k
    assert "protocol: not judged yet (2 of 3 seeds at 80000; the mean so far: not reached" in verdict(runs)
    steps, pearl = report.seed_curves(runs, "return")  # against PEARL: the headline's seeds, not cut at seed 2's 40k
    text = report.markdown("HalfCheetahVel-v0", runs, steps, pearl, report.seed_curves(runs, "algorithm2_return")[1])
    assert "VIBMetaSAC: mean of 2 seed(s)" in text and "| 80,000 (VIBMetaSAC's last) | — | -40.0 | — |" in text


def _pearl_logs(root, seeds):
    """PEARL-format logs (rlkit's progress.csv) of every PEARL task: {seed: [(env steps, return), ...]}."""
    for task in _benchmark("pearl_logs").PEARL_TASKS.values():
        for seed, rows in seeds.items():
            (root / task / seed).mkdir(parents=True)
            lines = ["Epoch,Number of env steps total,AverageReturn_all_test_tasks"]
            lines += [f"{i},{steps},{value}" for i, (steps, value) in enumerate(rows)]
            (root / task / seed / "progress.csv").write_text("\n".join(lines) + "\n")


def test_against_pearl_sets_pearls_logged_seed_mean_beside_ours_in_log_steps_and_says_where_not_reached(
    tmp_path, monkeypatch
):
    logs, report = _benchmark("pearl_logs"), _benchmark("pearl_curve_report")
    seed0 = [(0, 0.0), (400_000, 100.0), (600_000, 300.0), (1_200_000, 500.0)]
    _pearl_logs(tmp_path / "logs", {"0": seed0, "1": [(0, 0.0), (500_000, 100.0), (800_000, 400.0)]})
    logs.main(["--logs", str(tmp_path / "logs"), "--out", str(tmp_path / "pearl_logs.json")])
    written = json.loads((tmp_path / "pearl_logs.json").read_text())["families"]["Walker2dParams-v0"]["at"]
    assert written["500000"]["per_seed"] == {"0": 200.0, "1": 100.0}  # linear between the logged rows
    assert written["1000000"]["per_seed"] == {"0": pytest.approx(300 + 200 * 4 / 6), "1": None}  # past seed 1's log
    monkeypatch.setattr(report, "PEARL_LOGS", tmp_path / "pearl_logs.json")
    steps = np.array([250_000, 1_000_000, 2_000_000])
    pearl = np.array([[100.0, 300.0, 400.0], [200.0, 500.0, np.nan]])  # seed 1 stopped at 1M
    assert report.mean_at(steps, pearl, 500_000) == pytest.approx(150 + 0.5 * (400 - 150))  # halfway in log steps
    assert report.mean_at(steps, pearl, 2_000_000) is None
    runs = [{"curve": [{"env_steps": 2_000_000}]}, {"curve": [{"env_steps": 1_000_000}]}]  # both past 500k
    record = report.against_pearl("Walker2dParams-v0", runs, steps, pearl)
    rows = {r["env_steps"]: r for r in record["at_anchors"]}
    assert rows[1_000_000] == {"env_steps": 1_000_000, "pearl": 433.3, "ours": 400.0, "gap": pytest.approx(-33.3)}
    assert rows[500_000] == {"env_steps": 500_000, "pearl": 150.0, "ours": 275.0, "gap": pytest.approx(125.0)}
    assert record["last"] == {"env_steps": 1_000_000, "ours": 400.0} and record["pearl_task"] == "walker-rand-params"
    assert report.against_pearl("Walker2dVel-v0", runs, steps, pearl) is None  # PEARL has no such task
    assert "| 1,000,000 | 433.3 | 400.0 | -33.3 |" in report.against_pearl_lines(record)
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="no column"):
        logs.read_progress(tmp_path / "bad.csv")


def test_velocity_tracking_records_each_test_tasks_velocities_against_its_target(tmp_path):
    """An untrained model on HalfCheetahVel: per test task, the prior and posterior episodes' velocities and errors
    are those of the episodes it ran (one recorder, PEARL's protocol), with the target of that task."""
    tracking = _benchmark("velocity_tracking")
    model = tiny_model("HalfCheetahVel-v0", n_train_tasks=4, n_test_tasks=2)
    data = tracking.track(model, "HalfCheetahVel-v0", n_episodes=2, n_exploration_episodes=1, seed=0)
    assert [t["task_id"] for t in data["tasks"]] == list(model.env.test_task_ids)
    for t in data["tasks"]:
        assert t["target"] == model.env.tasks[t["task_id"]]["velocity"]  # each episode grouped with its own task
        assert t["prior_error"] >= 0 and t["posterior_error"] >= 0
        assert abs(t["prior_velocity"] - t["target"]) <= t["prior_error"] + 1e-9  # |mean| <= mean |.|
    assert data["posterior_error"] == pytest.approx(np.mean([t["posterior_error"] for t in data["tasks"]]))
    assert -1.0 <= data["correlation"] <= 1.0
    model.save(tmp_path / "m.zip")
    tracking.main(
        [
            "--model",
            str(tmp_path / "m.zip"),
            "--env",
            "HalfCheetahVel-v0",
            "--episodes",
            "2",
            "--exploration-episodes",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    assert "| task | target v* |" in (tmp_path / "velocity_tracking_HalfCheetahVel.md").read_text()


def test_seeds_of_different_lengths_share_the_500k_row_and_the_headline_averages_all_three_there():
    report = _benchmark("pearl_curve_report")
    runs = [_run(seed, []) for seed in range(3)]
    runs[0]["curve"] = [{"env_steps": s, "return": r} for s, r in [(40_000, 0.0), (480_000, 600.0), (520_002, 640.0)]]
    runs[0]["curve"] += [{"env_steps": 797_137, "return": 650.0}]  # a longer run, cut by its budget
    runs[1]["curve"] = [{"env_steps": 40_001, "return": 10.0}, {"env_steps": 500_002, "return": 630.0}]
    runs[2]["curve"] = [{"env_steps": 40_000, "return": 20.0}, {"env_steps": 500_001, "return": 620.0}]
    steps, values = report.seed_curves(runs, "return")
    assert steps.tolist() == [40_001, 480_000, 500_002, 520_002, 797_137]  # 500,001 and 500,002 are one row
    seed0 = 600 + 40 * np.log(500_002 / 480_000) / np.log(520_002 / 480_000)  # in log steps
    assert values[:, 2] == pytest.approx([seed0, 630.0, 620.0])
    assert np.isnan(values[1:, 3:]).all() and not np.isnan(values[0]).any()
    assert report.full_seeds(runs) == [0, 1, 2]
    assert report.headline(steps, values) == (3, 500_002, pytest.approx((seed0 + 1250) / 3))
    runs[2]["curve"] = runs[2]["curve"][:1]  # a seed stopped at 40k is left out of the headline
    steps, values = report.seed_curves(runs, "return")
    assert report.full_seeds(runs) == [0, 1]
