"""benchmarks/reproduce.py: the grid's run configs, its tables, its refusals, and a tiny
grid that runs and skips its finished runs when called again."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import load_script
from reprdice.data import save_dataset
from reprdice.data.synthetic import linear_system_episodes

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests/benchmarks/ is two down


def _run(*args: str) -> str:
    result = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=600, env={"OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl",
                                              "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def _load_benchmark(name: str):
    return load_script(ROOT / "benchmarks" / f"{name}.py", f"benchmark_{name}")


def test_every_reproduction_budget_gives_valid_runs_of_every_algorithm(tmp_path):
    # A budget whose evaluation interval the log interval does not divide once crashed a
    # grid only after an hour of pre-training; the run configs are checked here instead.
    # Building the options checks them as ``reprdice train`` and ``pretrain`` do.
    reproduce = _load_benchmark("reproduce")
    for name, budget in reproduce.BUDGETS.items():
        for experiment, algo, uses_medium, setting in reproduce.GRID:
            job = reproduce.Job("train", "hopper", 0, str(tmp_path / name / algo), algo,
                                "medium.npz" if uses_medium else None,
                                "repr" if setting else None)
            config = reproduce.run_config(job, budget)
            assert config.steps == budget.steps and config.checkpoint_every % config.log_every == 0
            assert config.algorithm_config().batch_size == budget.algo_overrides.get(
                algo, {}).get("batch_size", 256)
            if setting is not None:
                pretrain = reproduce.pretrain_options(
                    reproduce.Job("pretrain", "hopper", 0, "repr", setting=setting,
                                  medium=job.medium), budget)
                assert pretrain.pretraining_config() == reproduce.representation_config(
                    budget, setting)
                assert pretrain.datasets == ((job.medium,) if uses_medium else ())


@pytest.mark.slow
def test_reproduce_tiny_grid_runs_then_resumes(tmp_path):
    expert, medium = tmp_path / "expert.npz", tmp_path / "medium.npz"
    save_dataset(linear_system_episodes(1, 60, seed=0), expert)
    save_dataset(linear_system_episodes(40, 30, seed=1, expert=False, terminate_first=False), medium)
    args = ["benchmarks/reproduce.py", "--budget", "tiny", "--tasks", "hopper", "--seeds", "1",
            "--algos", "bc", "dwbc", "--out", str(tmp_path / "grid"),
            "--expert-dataset", str(expert), "--medium-dataset", str(medium)]
    first = _run(*args)
    assert "2 job(s) to run" in first and "(1)" in first
    import importlib.util
    if importlib.util.find_spec("matplotlib") is None:  # the optional 'bench' extra
        assert "no plots: matplotlib is missing" in first
    else:
        assert (tmp_path / "grid" / "experiment1.png").stat().st_size > 0
    assert "mean normalised score from 60% of training on" in first
    again = _run(*args)
    assert "0 job(s) to run" in again


def test_late_level_is_the_mean_of_the_last_forty_percent_of_the_curve(capsys):
    reproduce = _load_benchmark("reproduce")
    curve = [(step, float(step // 1000)) for step in range(1000, 11000, 1000)]  # 1, ..., 10
    assert reproduce.late_level(curve) == pytest.approx((6 + 7 + 8 + 9 + 10) / 5)
    assert reproduce.late_level([(500, 42.0)]) == 42.0
    assert reproduce.late_level([]) is None
    runs = [{"normalized_score": 10.0, "curve": curve}, {"normalized_score": 20.0, "curve": []}]
    reproduce.print_table({("1", "hopper", "bc"): runs}, ["hopper"], "late")
    bc_row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("bc "))
    assert "8.0 +-   0.0 (1)" in bc_row  # the run without a curve has no late level


def test_runs_that_predate_the_logged_action_error_get_it_from_their_policy(tmp_path, capsys,
                                                                          hopper_expert_file):
    import json
    from dataclasses import asdict

    import numpy as np

    from reprdice.algos import make_config
    from reprdice.data import Normalizer, load_dataset
    from reprdice.evaluation.protocol import action_error
    from reprdice.nets import TanhGaussianActor
    from reprdice.policies import ActorPolicy

    reproduce = _load_benchmark("reproduce")
    run = tmp_path / "experiment1" / "hopper" / "bc" / "seed0"
    run.mkdir(parents=True)
    policy = ActorPolicy(TanhGaussianActor(11, 3, hidden=(8,)), Normalizer.identity(11))
    policy.save(run / "policy.pt")
    (run / "config.json").write_text(json.dumps({
        "run": {"algo": "bc", "task": "hopper", "algo_config": {}},
        "algo_config": json.loads(json.dumps(asdict(make_config("bc", {})))),
        "data": {"expert_dataset": str(hopper_expert_file), "expert_episodes": 1}}))
    (run / "summary.json").write_text(json.dumps({"normalized_score": 5.0,
                                                  "action_mse_demos": 0.0123}))
    (run / "metrics.jsonl").write_text("")
    [found] = reproduce.collect_results(tmp_path)[("1", "hopper", "bc")]
    rows = load_dataset(hopper_expert_file).select([1, 2]).transitions()  # all but the first
    expected = action_error(policy, rows.observations, rows.actions)
    assert found["action_mse_held_out"] == pytest.approx(expected)
    assert np.isfinite(expected) and expected > 0
    reproduce.print_table({("1", "hopper", "bc"): [found]}, ["hopper"], "held_out")
    out = capsys.readouterr().out
    assert "action MSE on held-out expert episodes" in out
    assert f"{expected:8.4f} +- " in out
    # The fit to the imitated demonstrations comes from the run's summary as it is.
    reproduce.print_table({("1", "hopper", "bc"): [found]}, ["hopper"], "demos")
    out = capsys.readouterr().out
    assert "action MSE on the imitated demonstrations" in out and "  0.0123 +- " in out


def test_reproduction_table_leaves_out_runs_made_with_an_older_default(tmp_path):
    # A finished run records its whole algorithm config; one made before a default changed
    # (here: before penalize_features existed, or with it off) is reported, not tabled.
    import json
    from dataclasses import asdict

    from reprdice.algos import make_config

    reproduce = _load_benchmark("reproduce")
    current = json.loads(json.dumps(asdict(make_config("reprdice", {}))))
    cases = {"current": current,
             "older": {k: v for k, v in current.items() if k != "penalize_features"},
             "flipped": {**current, "penalize_features": not current["penalize_features"]},
             # normalizer came later. Before it, a run used the representation's statistics:
             # the expert ones on expert data alone (the current default), not with
             # auxiliary data.
             "before_normalizer": {k: v for k, v in current.items() if k != "normalizer"},
             "before_normalizer_aux": {k: v for k, v in current.items() if k != "normalizer"}}
    for name, algo_config in cases.items():
        run = tmp_path / "experiment1" / name / "reprdice" / "seed0"
        run.mkdir(parents=True)
        aux = ["medium.npz"] if name.endswith("_aux") else []
        (run / "config.json").write_text(json.dumps({
            "run": {"algo": "reprdice", "algo_config": {}, "aux_datasets": aux},
            "algo_config": algo_config}))
        (run / "summary.json").write_text(json.dumps({"normalized_score": 50.0}))
        (run / "metrics.jsonl").write_text("")
    stale: dict = {}
    results = reproduce.collect_results(tmp_path, stale)
    assert sorted(results) == [("1", "before_normalizer", "reprdice"), ("1", "current", "reprdice")]
    assert {Path(run).parts[-3]: fields for run, fields in stale.items()} == {
        "older": ["penalize_features"], "flipped": ["penalize_features"],
        "before_normalizer_aux": ["normalizer"]}
    # Overrides the run asked for are part of what it should be, not staleness.
    asked = tmp_path / "experiment1" / "current" / "reprdice" / "seed0" / "config.json"
    saved = json.loads(asked.read_text())
    saved["run"]["algo_config"] = {"batch_size": 64}
    saved["algo_config"]["batch_size"] = 64
    asked.write_text(json.dumps(saved))
    assert reproduce.stale_fields(asked.parent) == []



# The algorithm config fields that the runs behind docs/results/ were written with (their
# config.json files). A field added since must say, in PREDATED_FIELDS, what the code did
# before it; otherwise every run made before it drops out of the tables at once, as all
# the DICE runs did when bc_weight came in.
FIELDS_OF_KEPT_RUNS = {
    "bc": {"batch_size", "hidden", "lr", "orthogonal_reg", "weight_decay"},
    "valuedice": {"actor_average", "actor_hidden", "actor_lr", "actor_lr_decay_steps",
                  "batch_size", "dual_steps", "gamma", "gradient_penalty",
                  "gradient_penalty_target", "hidden", "initial_states", "orthogonal_reg",
                  "precision", "q_lr", "reference_actor", "replay_weight", "update_order"},
    "reprdice": {"actor_average", "actor_hidden", "actor_lr", "actor_lr_decay_steps",
                 "batch_size", "dual_lr", "dual_steps", "f_hidden", "gamma",
                 "gradient_penalty", "gradient_penalty_target", "initial_states", "normalizer",
                 "orthogonal_reg", "penalize_features", "precision", "reference_actor",
                 "repr_batch_size", "repr_feature_dim", "repr_hidden", "repr_log_reg",
                 "repr_lr", "repr_negatives", "repr_precision", "repr_steps", "update_order",
                 # ReprValueDICE's penalty points changed default: runs made before these
                 # fields are stale (the results pages say which rows used the old points).
                 "penalty_points", "f_input"}}


@pytest.mark.parametrize("algo", sorted(FIELDS_OF_KEPT_RUNS))
def test_a_run_written_before_a_new_field_stays_in_the_table(tmp_path, algo):
    import json
    from dataclasses import asdict, fields

    from reprdice.algos import make_config

    reproduce = _load_benchmark("reproduce")
    current = json.loads(json.dumps(asdict(make_config(algo, {}))))
    new_fields = {f.name for f in fields(make_config(algo, {}))} - FIELDS_OF_KEPT_RUNS[algo]
    assert new_fields <= set(reproduce.PREDATED_FIELDS), (
        f"{algo}: say in PREDATED_FIELDS what the code did before "
        f"{sorted(new_fields - set(reproduce.PREDATED_FIELDS))}")
    # A run of that time, with the values the current defaults give the fields it has.
    run = tmp_path / "experiment1" / "hopper" / algo / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({
        "run": {"algo": algo, "algo_config": {}, "aux_datasets": []},
        "algo_config": {k: v for k, v in current.items() if k in FIELDS_OF_KEPT_RUNS[algo]}}))
    # Stale only if a new field's default changed what the code does; then the kept runs
    # really are stale, and this list should move on with them.
    assert reproduce.stale_fields(run) == []


def test_stale_runs_are_set_aside_not_deleted(tmp_path):
    # --rerun-stale: a finished run made before the reference actor became the default is
    # stale; set_aside moves it under GRID/stale/ (numbered when one is already there).
    import json
    from dataclasses import asdict

    from reprdice.algos import make_config

    reproduce = _load_benchmark("reproduce")
    budget = reproduce.BUDGETS["tiny"]
    current = json.loads(json.dumps(asdict(make_config("valuedice", {}))))
    assert current["reference_actor"] is True
    runs = {}
    for name, algo_config in {"current": current,
                              "predates": {k: v for k, v in current.items()
                                           if k != "reference_actor"}}.items():
        run = runs[name] = tmp_path / "experiment1" / name / "valuedice" / "seed0"
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({
            "run": {"algo": "valuedice", "algo_config": {}}, "algo_config": algo_config}))
        (run / "summary.json").write_text(json.dumps({"normalized_score": 1.0}))
    assert not reproduce.run_is_stale(runs["current"], budget)
    assert reproduce.run_is_stale(runs["predates"], budget)
    moved = reproduce.set_aside(runs["predates"], tmp_path)
    assert moved == tmp_path / "stale" / "experiment1" / "predates" / "valuedice" / "seed0"
    assert (moved / "summary.json").exists() and not runs["predates"].exists()
    runs["predates"].mkdir(parents=True)
    assert reproduce.set_aside(runs["predates"], tmp_path).name == "seed0.1"

def test_grid_does_not_reuse_a_representation_made_with_another_config(tmp_path):
    # Experiment 2's representation uses all states as negatives; one made before that
    # (expert negatives) is listed, not reused, and the finished run on it is not tabled.
    import argparse
    import json
    from dataclasses import asdict

    reproduce = _load_benchmark("reproduce")
    budget = reproduce.BUDGETS["tiny"]
    wanted = reproduce.representation_config(budget, "expert+medium")
    assert wanted.negatives == "all"
    assert reproduce.representation_config(budget, "expert").negatives == "expert"
    old = tmp_path / "representations" / "hopper" / "expert+medium" / "seed0"
    old.mkdir(parents=True)
    saved = json.loads(json.dumps(asdict(wanted)))
    (old / "representation.json").write_text(json.dumps({"config": {**saved, "negatives": "expert"}}))
    fresh = tmp_path / "representations" / "hopper" / "expert" / "seed0"
    fresh.mkdir(parents=True)
    expert_saved = json.loads(json.dumps(asdict(reproduce.representation_config(budget, "expert"))))
    # Saved before a field was added: the field's default is what it was trained with.
    del expert_saved["counterfactual_weight"]
    (fresh / "representation.json").write_text(json.dumps({"config": expert_saved}))
    assert reproduce.stale_representations(tmp_path, budget) == {str(old): ["negatives"]}

    run = tmp_path / "experiment2" / "hopper" / "reprdice" / "seed0"
    run.mkdir(parents=True)
    from reprdice.algos import make_config
    (run / "config.json").write_text(json.dumps({
        "run": {"algo": "reprdice", "algo_config": {}, "representation": str(old)},
        "algo_config": json.loads(json.dumps(asdict(make_config("reprdice", {}))))}))
    (run / "summary.json").write_text(json.dumps({"normalized_score": 4.0}))
    (run / "metrics.jsonl").write_text("")
    stale: dict = {}
    assert reproduce.collect_results(tmp_path, stale, budget) == {}
    assert stale == {str(run): ["representation.negatives"]}
    assert list(reproduce.collect_results(tmp_path)) == [("2", "hopper", "reprdice")]

    expert, medium = tmp_path / "expert.npz", tmp_path / "medium.npz"
    save_dataset(linear_system_episodes(1, 60, seed=0), expert)
    save_dataset(linear_system_episodes(40, 30, seed=1, expert=False, terminate_first=False), medium)
    args = argparse.Namespace(budget="tiny", tasks=["hopper"], seeds=1, first_seed=0, counterfactuals=0,
                              experiments=["1", "2"], algos=["reprdice"], expert_dataset=str(expert),
                              medium_dataset=str(medium), rerun_stale=False, overrides={},
                              expert_episodes=None)
    jobs = reproduce.plan(args, tmp_path)
    # Experiment 1's representation is finished and current, so only its run is left;
    # experiment 2's is stale, so neither it nor its run is scheduled.
    assert [(j.kind, Path(j.out).parts[-3:]) for j in jobs] == [
        ("train", ("hopper", "reprdice", "seed0"))]
    assert Path(jobs[0].out).parts[-4] == "experiment1"


def test_grid_overrides_are_checked_and_reach_every_run(tmp_path):
    import argparse
    import json

    reproduce = _load_benchmark("reproduce")
    assert reproduce.parse_overrides(["bc.lr=1e-5", "bc.batch_size=32"]) == {
        "bc": {"lr": "1e-5", "batch_size": "32"}}
    for bad, reason in [("bc.lr", "expected ALGO.FIELD=VALUE"), ("lr=1e-5", "expected ALGO"),
                        ("sac.lr=1", "unknown algorithm 'sac'"),
                        ("bc.lrr=1", "unknown BCConfig field"), ("bc.lr=fast", "lr: cannot use")]:
        with pytest.raises(ValueError, match=reason):
            reproduce.parse_overrides([bad])

    expert, medium = tmp_path / "expert.npz", tmp_path / "medium.npz"
    save_dataset(linear_system_episodes(1, 60, seed=0), expert)
    save_dataset(linear_system_episodes(40, 30, seed=1, expert=False, terminate_first=False), medium)

    def args(overrides):
        return argparse.Namespace(budget="tiny", tasks=["hopper"], seeds=2, first_seed=0, counterfactuals=0,
                                  experiments=["1"], algos=["bc"], expert_dataset=str(expert), medium_dataset=None,
                                  rerun_stale=False, overrides=overrides, expert_episodes=None)

    jobs = reproduce.plan(args({"bc": {"lr": "1e-5"}}), tmp_path)
    assert [job.seed for job in jobs] == [0, 1]
    budget = reproduce.BUDGETS["tiny"]
    # The budget's own override (tiny: batch size 64) stays; --set adds to it.
    assert reproduce.run_config(jobs[0], budget).algo_config == {"batch_size": 64, "lr": 1e-5}
    # A finished run made with other overrides is refused, not tabled as this grid's.
    run = Path(jobs[0].out)
    run.mkdir(parents=True)
    (run / "summary.json").write_text("{}")
    (run / "config.json").write_text('{"run": {"algo_config": {"batch_size": 64}}}')
    with pytest.raises(ValueError, match="made with {'batch_size': 64}"):
        reproduce.plan(args({"bc": {"lr": "1e-5"}}), tmp_path)
    # Without --set that run is the grid's own (finished), and seed 1 is left to run.
    assert [(job.seed, job.overrides) for job in reproduce.plan(args({}), tmp_path)] == [(1, ())]
    # An override is the value it stands for, however it was written (an older run's
    # config.json holds it as the string given).
    for written in ("1e-5", "0.00001", 1e-5):
        (run / "config.json").write_text(json.dumps(
            {"run": {"algo_config": {"batch_size": 64, "lr": written}}}))
        assert [job.seed for job in reproduce.plan(args({"bc": {"lr": "1e-05"}}), tmp_path)] == [1]
    # One of a field the algorithm no longer has is not this grid's.
    (run / "config.json").write_text(json.dumps(
        {"run": {"algo_config": {"batch_size": 64, "learning_rate": "1e-5"}}}))
    with pytest.raises(ValueError, match="learning_rate"):
        reproduce.plan(args({}), tmp_path)
    # --first-seed adds seeds after those: seeds 3 and 4, none of them finished.
    later = args({})
    later.first_seed = 3
    assert [job.seed for job in reproduce.plan(later, tmp_path)] == [3, 4]


def test_representation_overrides_reach_the_grid_representations(tmp_path):
    import argparse
    import json
    from dataclasses import asdict

    reproduce = _load_benchmark("reproduce")
    overrides = reproduce.parse_overrides(["representation.steps=0", "reprdice.actor_lr=1e-4"])
    assert overrides == {"representation": {"steps": "0"}, "reprdice": {"actor_lr": "1e-4"}}
    for bad, reason in [("representation.stepz=0", "unknown RepresentationConfig field"),
                        ("representation.steps=-1", "steps: must be at least 0, got -1")]:
        with pytest.raises(ValueError, match=reason):
            reproduce.parse_overrides([bad])
    tiny = reproduce.BUDGETS["tiny"]
    budget = reproduce.with_representation_overrides(tiny, overrides)
    assert reproduce.with_representation_overrides(tiny, {"bc": {"lr": "1"}}) is tiny
    for setting in reproduce.SETTINGS:
        config = reproduce.representation_config(budget, setting)
        assert config.steps == 0  # the override, over the budget's 100
        assert config.feature_dim == 32  # the budget's own fields stay
    # A representation the grid made without the override is stale there, not reused.
    made = tmp_path / "representations" / "hopper" / "expert" / "seed0"
    made.mkdir(parents=True)
    saved = json.loads(json.dumps(asdict(reproduce.representation_config(tiny, "expert"))))
    (made / "representation.json").write_text(json.dumps({"config": saved}))
    assert reproduce.stale_representations(tmp_path, budget) == {str(made): ["steps"]}
    assert reproduce.stale_representations(tmp_path, tiny) == {}
    expert = tmp_path / "expert.npz"
    save_dataset(linear_system_episodes(1, 60, seed=0), expert)
    args = argparse.Namespace(budget="tiny", tasks=["hopper"], seeds=1, first_seed=0, counterfactuals=0,
                              experiments=["1"], algos=["reprdice"], expert_dataset=str(expert),
                              medium_dataset=None, rerun_stale=False, overrides=overrides,
                              expert_episodes=None)
    assert reproduce.plan(args, tmp_path) == []
    # The reprdice run itself gets only its own algorithm's overrides.
    made.joinpath("representation.json").unlink()
    pretrain_job, train_job = reproduce.plan(args, tmp_path)
    assert (pretrain_job.kind, train_job.overrides) == ("pretrain", (("actor_lr", "1e-4"),))


@pytest.mark.parametrize("option, refusal", [
    (["--set", "bc.lr=1e-5"], "--set needs --out"),
    (["--expert-episodes", "10"], "--expert-episodes needs"),
    (["--expert-episodes", "0", "--out", "unused"], "--expert-episodes needs a count")])
def test_reproduce_refuses_a_changed_grid_without_its_own_folder(option, refusal):
    # A grid of other overrides or demonstration counts would mix with the default one.
    result = subprocess.run([sys.executable, "benchmarks/reproduce.py", *option, "--table-only"],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert refusal in result.stderr and "Traceback" not in result.stderr


def test_grid_on_more_demonstrations_reaches_every_job_and_keeps_apart(tmp_path):
    import argparse
    import json

    reproduce = _load_benchmark("reproduce")
    expert, medium = tmp_path / "expert.npz", tmp_path / "medium.npz"
    save_dataset(linear_system_episodes(4, 30, seed=0), expert)
    save_dataset(linear_system_episodes(80, 20, seed=1, expert=False, terminate_first=False), medium)

    def args(count):
        return argparse.Namespace(budget="tiny", tasks=["hopper"], seeds=1, first_seed=0, counterfactuals=0,
                                  experiments=["1", "2"], algos=["reprdice"],
                                  expert_dataset=str(expert), medium_dataset=str(medium),
                                  rerun_stale=False, overrides={}, expert_episodes=count)

    jobs = reproduce.plan(args(2), tmp_path)
    assert [job.expert_episodes for job in jobs] == [2] * 4  # two pre-trainings, two runs
    train = [job for job in jobs if job.kind == "train"]
    assert {reproduce.run_config(job, reproduce.BUDGETS["tiny"]).expert_episodes
            for job in train} == {2}
    # Experiment 2 adds 40x the demonstrations in medium episodes.
    assert {job.medium for job in train} == {None, str(tmp_path / "data" / "hopper" / "medium_80ep.npz")}
    # Without the flag, the paper's count (1 on Hopper) and its own 40-episode medium subset.
    assert {job.expert_episodes for job in reproduce.plan(args(None), tmp_path)} == {1}
    # A representation or a finished run on another count is refused, not reused or tabled.
    pretrain = next(job for job in jobs if job.kind == "pretrain")
    Path(pretrain.out).mkdir(parents=True)
    from dataclasses import asdict
    setting = Path(pretrain.out).parts[-2]
    config = json.loads(json.dumps(asdict(reproduce.representation_config(
        reproduce.BUDGETS["tiny"], setting))))
    Path(pretrain.out, "representation.json").write_text(json.dumps(
        {"config": config, "provenance": {"expert_episodes": 2}}))
    with pytest.raises(ValueError, match="pre-trained on 2 demonstration\\(s\\), not 1"):
        reproduce.plan(args(None), tmp_path)
    Path(pretrain.out, "representation.json").unlink()
    run = Path(train[0].out)
    run.mkdir(parents=True)
    (run / "summary.json").write_text("{}")
    (run / "config.json").write_text(json.dumps({"run": {"algo_config": {"batch_size": 64},
                                                         "expert_episodes": 2}}))
    assert train[0] not in reproduce.plan(args(2), tmp_path)  # finished, the grid's own
    with pytest.raises(ValueError, match="made on 2 demonstration\\(s\\), not 1"):
        reproduce.plan(args(None), tmp_path)
    # More than the data holds: refused before anything runs, naming both counts.
    with pytest.raises(ValueError, match="--expert-episodes 5: the expert data of hopper has 4"):
        reproduce.plan(args(5), tmp_path)
    with pytest.raises(ValueError, match="needs 120 medium episodes .* has 80"):
        reproduce.plan(args(3), tmp_path)
