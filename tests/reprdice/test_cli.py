import json
import subprocess
import sys

import numpy as np
import pytest

from reprdice.cli import main

SUBCOMMANDS = ["collect", "import", "train", "pretrain", "sweep", "eval", "algos", "experts", "info",
               "demo"]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_explains_its_options(command, capsys):
    assert main([command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "usage: reprdice" in text
    # Every option carries a help text.
    option_lines = [line for line in text.splitlines() if line.strip().startswith("--")]
    assert option_lines
    assert all(len(line.split(None, 2)) >= 2 for line in option_lines)


def test_collect_is_deterministic_and_info_reads_it(tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    for out in (a, b):
        assert main(["collect", "--task", "hopper", "--quality", "random", "--episodes", "3",
                     "--seed", "5", "--out", str(out)]) == 0
    assert a.read_bytes() == b.read_bytes()
    capsys.readouterr()
    assert main(["info", str(a), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 3 and info["metadata"]["source_policy"] == "random"


def test_collect_refuses_an_action_mode_without_a_gaussian_in_one_line(tmp_path):
    out = tmp_path / "random.npz"
    result = subprocess.run([sys.executable, "-m", "reprdice.cli", "collect", "--task", "hopper",
                             "--quality", "random", "--actions", "sampled", "--episodes", "1",
                             "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--actions" in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()


def test_import_bad_file_fails_with_one_line(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, states=np.zeros((3, 11)), actions=np.zeros((3, 3)), dones=np.zeros(3))
    out = tmp_path / "out.npz"
    result = subprocess.run([sys.executable, "-m", "reprdice.cli", "import", "--format",
                             "valuedice", str(bad), "--task", "hopper", "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "next_states" in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()


def test_import_good_file_then_train_and_eval_on_it(tmp_path, capsys):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(40, 11)).astype(np.float32)
    next_states = np.concatenate([states[1:], rng.normal(size=(1, 11))]).astype(np.float32)
    src = tmp_path / "vd.npz"
    np.savez(src, states=states, actions=rng.uniform(-1, 1, (40, 3)), next_states=next_states,
             dones=np.zeros(40))
    data = tmp_path / "imported.npz"
    assert main(["import", "--format", "valuedice", str(src), "--task", "hopper", "--out", str(data)]) == 0
    run = tmp_path / "run"
    assert main(["train", "--algo", "bc", "--task", "hopper", "--expert-dataset", str(data),
                 "--steps", "100", "--eval-every", "0", "--eval-episodes", "2",
                 "--log-every", "50", "--checkpoint-every", "50", "--out", str(run), "--quiet"]) == 0
    assert (run / "summary.json").exists()
    capsys.readouterr()
    assert main(["eval", "--task", "hopper", "--policy", str(run), "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and len(result["returns"]) == 2


def test_experts_json_prints_the_manifest(capsys):
    assert main(["experts", "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    for task in ("halfcheetah", "hopper", "walker2d", "ant"):
        for quality in ("expert", "medium", "random"):
            assert {"mean", "std", "episodes"} <= set(manifest[task][quality])


def test_user_errors_are_one_line_not_tracebacks(tmp_path, capsys):
    assert main(["train", "--algo", "bc", "--task", "hopper", "--steps", "0",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["reprdice train: error: argument --steps: must be at least 1, got 0 "
                   "(see reprdice train --help)"]
    # Usage errors are one line too, and the minimum is an argparse type, so the
    # default-looking 0 of --episodes is refused rather than read as "the default".
    for argv in (["collect", "--task", "hopper", "--quality", "random", "--episodes", "0",
                  "--out", str(tmp_path / "c.npz")],
                 ["eval", "--task", "hopper", "--policy", "expert", "--episodes", "two"],
                 ["train", "--task", "hopper", "--out", str(tmp_path / "t")],
                 ["--threads", "0", "experts"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error: " in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "c.npz").exists()
    assert main(["eval", "--task", "hopper", "--policy", str(tmp_path / "missing")]) == 2
    assert "not a shipped policy name" in capsys.readouterr().err
    assert main(["train", "--algo", "bc", "--task", "hopper", "--set", "lr", "--out",
                 str(tmp_path / "s")]) == 2
    assert "FIELD=VALUE" in capsys.readouterr().err


def test_algos_lists_every_algorithm_and_each_ones_fields(capsys):
    from reprdice.algos import ALGORITHMS

    assert main(["algos"]) == 0
    listing = capsys.readouterr().out
    for name in [*ALGORITHMS, "representation"]:
        assert any(line.startswith(name + " ") for line in listing.splitlines()), name

    assert main(["algos", "valuedice"]) == 0
    text = capsys.readouterr().out
    assert "reprdice train --algo valuedice --set FIELD=VALUE" in text
    assert "bc_weight = 0.0  (float)" in text
    assert "initial_states = states  (str: states | next_states | starts | telescoped)" in text

    assert main(["algos", "representation", "--json"]) == 0
    entry = json.loads(capsys.readouterr().out)
    assert entry["command"] == "reprdice pretrain"
    fields = {f["name"]: f for f in entry["fields"]}
    assert fields["feature_dim"]["default"] == 1024 and fields["negatives"]["choices"] == ["expert", "all"]


def test_algos_refuses_an_unknown_name_in_one_line():
    result = subprocess.run([sys.executable, "-m", "reprdice.cli", "algos", "sac"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "'sac'" in result.stderr


def test_outputs_that_cannot_be_written_are_one_line_and_leave_nothing(tmp_path, capsys):
    src = tmp_path / "vd.npz"
    rng = np.random.default_rng(0)
    states = rng.normal(size=(10, 11)).astype(np.float32)
    np.savez(src, states=states, actions=rng.uniform(-1, 1, (10, 3)),
             next_states=np.roll(states, -1, axis=0), dones=np.zeros(10))
    existing_dir = tmp_path / "a-directory"
    existing_dir.mkdir()
    a_file = tmp_path / "a-file"
    a_file.write_text("not a directory")
    for out, says in ((existing_dir, "is a directory"), (a_file / "x.npz", "is a file")):
        assert main(["import", "--format", "valuedice", str(src), "--task", "hopper",
                     "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    assert sorted(p.name for p in existing_dir.iterdir()) == []
    # A run directory that is a file, and a bad option, leave no run directory behind.
    assert main(["train", "--algo", "bc", "--task", "hopper", "--steps", "10",
                 "--out", str(a_file)]) == 2
    assert "is a file, not a run directory" in capsys.readouterr().err
    assert a_file.read_text() == "not a directory"
    assert main(["train", "--algo", "bc", "--task", "hopper", "--set", "lr=-1",
                 "--out", str(tmp_path / "never")]) == 2
    assert capsys.readouterr().err.strip() == ("reprdice train: error: --set lr: must be "
                                               "greater than 0, got -1")
    assert not (tmp_path / "never").exists()
