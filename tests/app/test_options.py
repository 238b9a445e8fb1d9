"""One declaration of every option: the command line's flags, the API's job schemas (so
/openapi.json and the launch form, which is built from /api/kinds) and the checks at
submission all come from the dataclasses of reprdice.training.options."""

from __future__ import annotations

from dataclasses import dataclass

import pytest


def test_a_field_added_to_the_declaration_shows_in_the_cli_the_api_and_the_form(
        monkeypatch, client):
    from reprdice import cli
    from reprdice.config import option
    from reprdice.training import options

    from app.jobs import kinds

    @dataclass(frozen=True, kw_only=True)
    class WithWarmup(options.ImitateOptions):
        warmup_steps: int = option(7, ge=0, le=500)
        """updates before the actor learns"""

    monkeypatch.setattr(options, "ImitateOptions", WithWarmup)
    monkeypatch.setitem(kinds.KINDS, "imitate", ("train", "train an imitation policy", WithWarmup))
    kinds.job_kinds.cache_clear()
    try:
        # The command line: a flag with the field's help, default and bounds.
        parser = cli.build_parser()
        train_help = next(a for a in parser._subparsers._group_actions[0].choices["train"]._actions
                          if a.dest == "warmup_steps")
        assert train_help.option_strings == ["--warmup-steps"]
        assert train_help.help == "updates before the actor learns (default 7)"
        args = parser.parse_args(["train", "--algo", "bc", "--task", "hopper", "--out", "x",
                                  "--warmup-steps", "3"])
        assert cli.options_from_args(WithWarmup, args).warmup_steps == 3
        with pytest.raises(SystemExit):
            parser.parse_args(["train", "--algo", "bc", "--task", "hopper", "--out", "x",
                               "--warmup-steps", "501"])
        # The API's schema, which the launch form renders field by field.
        kinds_list = client.get("/api/kinds").json()["items"]
        schema = next(k for k in kinds_list if k["name"] == "imitate")["config_schema"]
        field = schema["properties"]["warmup_steps"]
        assert (field["default"], field["minimum"], field["maximum"]) == (7, 0, 500)
        assert field["description"] == "updates before the actor learns"
        # And the check at submission.
        assert kinds.validate_config("imitate", {"algo": "bc", "task": "hopper"})["warmup_steps"] == 7
        with pytest.raises(kinds.ConfigError) as error:
            kinds.validate_config("imitate", {"algo": "bc", "task": "hopper", "warmup_steps": -1})
        assert error.value.errors[0]["loc"] == ["config", "warmup_steps"]
    finally:
        kinds.job_kinds.cache_clear()


def test_every_job_option_is_a_cli_flag_of_its_command_and_a_field_of_its_schema():
    from reprdice.cli import build_parser
    from reprdice.config import describe

    from app.jobs.kinds import job_kinds

    commands = build_parser()._subparsers._group_actions[0].choices
    for kind in job_kinds().values():
        declared = {s.name for s in describe(kind.options) if not s.constraint.server_set}
        assert set(kind.model.model_fields) == declared, kind.name
        flags = {a.dest for a in commands[kind.command]._actions if a.option_strings}
        own = {"render_episodes", "width", "height", "fps", "max_steps", "projection"}
        assert declared - own <= flags, (kind.name, declared - own - flags)


def test_a_run_from_the_shell_and_from_the_api_record_the_same_options():
    from reprdice.cli import build_parser, options_from_args
    from reprdice.config import to_dict
    from reprdice.training.options import ImitateOptions

    from app.jobs.kinds import validate_config

    args = build_parser().parse_args(
        ["train", "--algo", "valuedice", "--task", "hopper", "--out", "x", "--steps", "50",
         "--set", "actor_hidden=32,32", "--set", "bc_weight=0.5"])
    from_shell = to_dict(options_from_args(ImitateOptions, args))
    from_api = validate_config("imitate", {"algo": "valuedice", "task": "hopper", "steps": 50,
                                           "algo_config": {"actor_hidden": [32, 32],
                                                           "bc_weight": 0.5}})
    assert from_shell == from_api
    assert from_api["algo_config"] == {"actor_hidden": [32, 32], "bc_weight": 0.5}


def test_job_models_validate_choices_and_types():
    from app.jobs.kinds import ConfigError, validate_config

    assert validate_config("collect", {"task": "hopper", "quality": "expert"})["seed"] == 0
    for config, location in (({"task": "hopper", "quality": "superb"}, ["config", "quality"]),
                             ({"task": "hopper", "quality": "expert", "seed": -1},
                              ["config", "seed"]),
                             ({"task": "hopper", "quality": "expert", "episodes": "many"},
                              ["config", "episodes"])):
        with pytest.raises(ConfigError) as error:
            validate_config("collect", config)
        assert error.value.errors[0]["loc"] == location, config
    with pytest.raises(ConfigError) as error:
        validate_config("teleport", {})
    assert error.value.errors[0]["loc"] == ["kind"]


def test_config_paths_are_confined_to_the_roots_with_one_answer_outside(tmp_path):
    from app.jobs.kinds import ConfigError, validate_config

    root = tmp_path / "runs"
    root.mkdir()
    (root / "data.npz").write_bytes(b"")
    outside = tmp_path / "elsewhere.npz"
    outside.write_bytes(b"")
    (root / "link.npz").symlink_to(outside)  # a symlink out of the root is outside too
    base = {"algo": "bc", "task": "hopper"}
    config = validate_config("imitate", {**base, "expert_dataset": str(root / "data.npz")},
                             roots=[root])
    assert config["expert_dataset"] == str((root / "data.npz").resolve())
    messages = set()
    for path in (outside, tmp_path / "no-such.npz", root / "link.npz", "/etc/passwd"):
        with pytest.raises(ConfigError) as error:
            validate_config("imitate", {**base, "expert_dataset": str(path)}, roots=[root])
        (problem,) = error.value.errors
        assert problem["loc"] == ["config", "expert_dataset"]
        messages.add(problem["msg"].replace(str(path), "PATH"))
    assert len(messages) == 1  # whether or not it exists, the same answer
    # Inside the root: missing, or the wrong kind of thing, is said so.
    with pytest.raises(ConfigError, match="does not exist"):
        validate_config("imitate", {**base, "aux_datasets": [str(root / "gone.npz")]},
                        roots=[root])
    with pytest.raises(ConfigError, match="not a representation artifact"):
        validate_config("imitate", {**base, "algo": "reprdice", "representation": str(root)},
                        roots=[root])
    # A path the job this one waits for will write passes before it exists.
    pending = root / "job-7"
    config = validate_config("evaluate", {"task": "hopper", "policy": str(pending)},
                             roots=[root], pending=lambda path: path == pending.resolve())
    assert config["policy"] == str(pending.resolve())


def test_a_bad_algorithm_field_is_a_422_naming_it_and_queues_nothing(client):
    before = client.get("/api/jobs").json()["total"]
    response = client.post("/api/jobs", json={"kind": "imitate", "config": {
        "algo": "valuedice", "task": "hopper", "algo_config": {"actor_lr": -1}}})
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "config", "algo_config", "actor_lr"]
    assert error["msg"] == "must be greater than 0, got -1"
    assert client.get("/api/jobs").json()["total"] == before
