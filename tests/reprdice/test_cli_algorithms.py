"""``reprdice pretrain`` writes an artifact that ``reprdice train --algo reprdice
--representation DIR`` reuses; every algorithm trains from the CLI with the same summary;
mistakes end in one line on stderr."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from algo_support import linear_system_episodes
from reprdice.cli import main
from reprdice.data import save_dataset

TINY_REPR = ["--set", "feature_dim=16", "--set", "hidden=32,32", "--set", "batch_size=32"]


@pytest.fixture()
def files(tmp_path: Path) -> dict[str, str]:
    expert, aux = tmp_path / "expert.npz", tmp_path / "aux.npz"
    save_dataset(linear_system_episodes(2, 40, seed=0), expert)
    save_dataset(linear_system_episodes(3, 40, seed=1, expert=False, terminate_first=False), aux)
    return {"expert": str(expert), "aux": str(aux), "tmp": str(tmp_path)}


def _train(files: dict[str, str], algo: str, out: str, *extra: str) -> int:
    return main(["train", "--algo", algo, "--task", "hopper", "--expert-dataset", files["expert"],
                 "--steps", "4", "--log-every", "2", "--checkpoint-every", "2", "--eval-every", "0",
                 "--eval-episodes", "1", "--out", out, "--quiet", *extra])


def test_pretrain_then_train_reprdice_reusing_the_artifact(files, capsys):
    artifact = f"{files['tmp']}/rep"
    code = main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"],
                 "--dataset", files["aux"], "--steps", "20", "--seed", "3", "--out", artifact,
                 "--log-every", "10", "--eval-every", "10", "--quiet", *TINY_REPR])
    assert code == 0, capsys.readouterr().err
    assert "ranking accuracy" in capsys.readouterr().out
    meta = json.loads(Path(artifact, "representation.json").read_text())
    assert meta["provenance"]["seed"] == 3 and meta["provenance"]["aux_datasets"] == [files["aux"]]
    assert meta["config"]["feature_dim"] == 16 and meta["config"]["steps"] == 20
    metrics = [json.loads(line) for line in Path(artifact, "metrics.jsonl").read_text().splitlines()]
    assert any("repr/ranking_accuracy" in m for m in metrics)

    run = f"{files['tmp']}/run"
    assert _train(files, "reprdice", run, "--representation", artifact,
                  "--set", "actor_hidden=32,32", "--set", "f_hidden=32,32") == 0
    summary = json.loads(Path(run, "summary.json").read_text())
    assert summary["algo"] == "reprdice" and summary["finished"]
    config = json.loads(Path(run, "config.json").read_text())
    assert config["run"]["representation"] == artifact

    assert main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"],
                 "--steps", "2", "--out", artifact, "--quiet"]) == 2
    assert "already holds a representation" in capsys.readouterr().err
    assert main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"],
                 "--steps", "20", "--log-every", "10", "--checkpoint-every", "15",
                 "--out", f"{files['tmp']}/rep2", "--quiet"]) == 2
    error = capsys.readouterr().err
    assert "--checkpoint-every: must be a multiple of log_every (10), got 15" in error
    assert "Traceback" not in error and not Path(files["tmp"], "rep2").exists()
    # --steps 0: the untrained phi, mu (an ablation's control), with its diagnostics.
    assert main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"],
                 "--steps", "0", "--out", f"{files['tmp']}/rep0", "--quiet", *TINY_REPR]) == 0
    assert "ranking accuracy" in capsys.readouterr().out
    assert json.loads(Path(files["tmp"], "rep0", "representation.json").read_text())[
        "config"]["steps"] == 0
    assert main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"],
                 "--steps", "-1", "--out", f"{files['tmp']}/rep3", "--quiet"]) == 2
    assert "argument --steps: must be at least 0, got -1" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["valuedice", "demodice", "dwbc"])
def test_every_algorithm_trains_from_the_cli_with_auxiliary_data(files, algo, capsys):
    out = f"{files['tmp']}/{algo}"
    assert _train(files, algo, out, "--aux-dataset", files["aux"], "--set", "hidden=32,32") == 0
    summary = json.loads(Path(out, "summary.json").read_text())
    assert {"return_mean", "normalized_score", "steps", "wall_time_s"} <= set(summary)


def test_a_representation_pretrained_inline_is_saved_with_the_run_and_reusable(files):
    import torch

    from reprdice.algos.representation_artifact import Representation
    from reprdice.config import from_dict
    from reprdice.training import ImitateOptions
    from reprdice.training.loop import load_run_data
    from reprdice.training.pretraining import pretrain

    run, tiny = f"{files['tmp']}/inline", ["--set", "actor_hidden=32,32", "--set", "f_hidden=32,32"]
    inline = [f"--set-representation={field}" for field in (
        "feature_dim=16", "hidden=32,32", "steps=20", "batch_size=32", "negatives=all")]
    assert _train(files, "reprdice", run, "--aux-dataset", files["aux"], *tiny, *inline) == 0
    summary = json.loads(Path(run, "summary.json").read_text())
    assert summary["representation"] == f"{run}/representation"
    saved = Representation.load(summary["representation"])
    assert saved.feature_dim == 16 and saved.provenance["steps"] == 20
    assert saved.provenance["aux_datasets"] == [files["aux"]]
    # The run's own phi and mu: pre-training again from the run's config (same seed, same
    # data) gives tensors equal to the saved ones.
    run_config = from_dict(ImitateOptions, json.loads(Path(run, "config.json").read_text())["run"])
    original = pretrain(load_run_data(run_config), run_config.pretraining_config(),
                        seed=run_config.seed)
    for name, tensor in original.nets.state_dict().items():
        assert torch.equal(tensor, saved.nets.state_dict()[name]), name
    # ... and a later run reuses it like any artifact.
    assert _train(files, "reprdice", f"{files['tmp']}/reuse", "--representation",
                  summary["representation"], *tiny) == 0
    # A run that reuses an artifact saves no copy of it.
    assert not Path(files["tmp"], "reuse", "representation").exists()


class _StopAt:
    """A sink that raises at a given pre-training step, the way a killed job stops."""

    def __init__(self, step: int) -> None:
        self.step, self.records = step, []

    def log(self, step, metrics):
        if step == self.step:
            raise KeyboardInterrupt
        self.records.append((step, dict(metrics)))

    def close(self):
        pass


def test_a_run_stopped_during_its_inline_pretraining_resumes_it(files):
    from reprdice.training import ImitateOptions, train
    from reprdice.training.loop import RunError

    algo_config = {"actor_hidden": (32, 32), "f_hidden": (32, 32)}
    representation_config = {"feature_dim": 16, "hidden": (32, 32), "steps": 40,
                             "batch_size": 32}

    def config(out: str, **changes) -> tuple[ImitateOptions, str]:
        return ImitateOptions(**{
            "algo": "reprdice", "task": "hopper", "expert_dataset": files["expert"],
            "steps": 4, "log_every": 10, "checkpoint_every": 10, "eval_every": 0,
            "eval_episodes": 1, "algo_config": algo_config,
            "representation_config": representation_config, **changes}), out

    whole = train(*config(f"{files['tmp']}/whole"))
    out = f"{files['tmp']}/stopped"
    stopper = _StopAt(30)
    with pytest.raises(KeyboardInterrupt):
        train(*config(out), pretrain_sink=stopper)
    assert [step for step, _ in stopper.records] == [10, 20]  # the pre-training's own records
    assert Path(out, "representation", "checkpoint.pt").exists()  # from update 20
    assert not Path(out, "metrics.jsonl").exists()  # no imitation update yet
    # Another run's settings may not take the stopped pre-training over...
    with pytest.raises(RunError, match="holds a different run"):
        train(*config(out, seed=1))
    # ...the same run resumes it from update 20 and ends where the uninterrupted one does.
    resumed = train(*config(out))
    for name in ("representation/metrics.jsonl", "metrics.jsonl"):
        assert (_without_wall_time(Path(out, name))
                == _without_wall_time(Path(files["tmp"], "whole", name))), name
    assert resumed["return_mean"] == whole["return_mean"]
    assert not Path(out, "representation", "checkpoint.pt").exists()
    # Stopped after its pre-training and before its first checkpoint, a run keeps the
    # finished pre-training and starts its updates again.
    Path(out, "summary.json").unlink()
    assert train(*config(out))["return_mean"] == whole["return_mean"]


def _without_wall_time(path: Path) -> list[dict]:
    records = [json.loads(line) for line in path.read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


def test_mistakes_end_in_one_line(files, capsys):
    assert _train(files, "bc", f"{files['tmp']}/a", "--representation", "somewhere") == 2
    assert "does not use a pre-trained representation" in capsys.readouterr().err
    assert _train(files, "dwbc", f"{files['tmp']}/b") == 2
    err = capsys.readouterr().err
    assert "needs auxiliary data" in err and len(err.strip().splitlines()) == 1
    assert _train(files, "reprdice", f"{files['tmp']}/c", "--representation", "missing") == 2
    assert "not a representation artifact" in capsys.readouterr().err
    assert main(["pretrain", "--task", "hopper", "--expert-dataset", files["expert"], "--steps",
                 "2", "--out", f"{files['tmp']}/d", "--set", "negatives=random", "--quiet"]) == 2
    assert "--set negatives: 'random' is not one of expert, all" in capsys.readouterr().err


def test_eval_refuses_a_policy_of_another_observation_size(tmp_path, capsys):
    """E.g. a go2-trot policy from before its observation gained the gait clock."""
    from reprdice.data.normalizer import Normalizer
    from reprdice.nets import TanhGaussianActor
    from reprdice.policies import ActorPolicy

    hopper_policy = ActorPolicy(TanhGaussianActor(11, 3, hidden=(8,)), Normalizer.identity(11))
    hopper_policy.save(tmp_path / "policy.pt")
    code = main(["eval", "--task", "halfcheetah", "--policy", str(tmp_path), "--episodes", "1"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "reads 11 observation features and writes 3 actions" in err and "has 17 and 6" in err


def test_the_wall_time_of_a_run_counts_its_inline_pretraining(files):
    from reprdice.algos.representation_artifact import Representation
    from reprdice.training import ImitateOptions, train

    def run(out: str, **options):
        config = ImitateOptions(algo="reprdice", task="hopper", expert_dataset=files["expert"],
                                steps=2, log_every=1, checkpoint_every=2, eval_every=0,
                                eval_episodes=1,
                                algo_config={"actor_hidden": (32, 32), "f_hidden": (32, 32)},
                                representation_config={"feature_dim": 16, "hidden": (32, 32),
                                                       "steps": 200, "batch_size": 32})
        return train(config, out, **options)

    for name, stop_after in (("straight", None), ("resumed", 1)):
        out = f"{files['tmp']}/{name}"
        if stop_after is not None:  # stopped after one update, then resumed from it
            assert not run(out, stop_after=stop_after)["finished"]
        summary = run(out)
        pretraining = Representation.load(Path(out, "representation")).provenance["wall_time_s"]
        assert pretraining > 0
        # The run's clock starts before its pre-training: the first imitation record, two
        # orders of magnitude fewer updates of smaller networks, comes after all of it.
        first = json.loads(Path(out, "metrics.jsonl").read_text().splitlines()[0])
        assert first["step"] == 1 and first["wall_time_s"] > pretraining, name
        assert summary["wall_time_s"] >= first["wall_time_s"], name
