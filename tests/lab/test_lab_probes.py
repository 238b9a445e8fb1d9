"""The lab's probes run and measure what their docstrings say, on tiny inputs. They are
research tools, not product: these checks keep them runnable, no more."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import load_script

LAB = Path(__file__).resolve().parents[2] / "lab"  # tests/lab/ is two below the repository


def _load_probe(name: str):
    return load_script(LAB / f"{name}.py", f"lab_{name}")


def test_dice_toy_table_measures_each_run_and_refuses_bad_specs(capsys):
    toy = _load_probe("dice_toy")
    assert toy.main(["bc:hidden=16,16", "valuedice:hidden=16,16:actor_hidden=16,16:dual_steps=2",
                     "--steps", "40", "--every", "20", "--expert-steps", "60"]) == 0
    out = capsys.readouterr().out
    table = out[out.index("held-out action MSE"):].splitlines()
    assert table[1].split() == ["run", "20", "40"]
    rows = {line.split()[0]: line.split() for line in table[3:]}
    assert set(rows) == {"bc:hidden=16,16", "valuedice:hidden=16,16:actor_hidden=16,16:dual_steps=2"}
    for row in rows.values():
        errors = [float(v) for v in row[1:3]]
        assert all(0.0 < e < 10.0 for e in errors)  # finite, and a mean-action error
    # The error is against the expert's own action, the one its demonstrations record.
    from reprdice.data.synthetic import expert_action, linear_system_episodes

    states = linear_system_episodes(1, 50, seed=3, terminate_first=False).episode(0)["observations"]
    np.testing.assert_allclose(expert_action(states[:-1]),
                               linear_system_episodes(1, 50, seed=3, terminate_first=False)
                               .episode(0)["actions"], atol=1e-6)
    for bad, reason in [("sac", "unknown algorithm 'sac'"), ("bc:lr", "expected FIELD=VALUE"),
                        ("bc:lrr=1", "unknown BCConfig field"),
                        ("bc:representation.steps=10", "bc pre-trains no representation"),
                        ("reprdice:representation.stepz=10", "did you mean steps"),
                        ("reprdice:representation.negatives=some",
                         "negatives: 'some' is not one of")]:
        with pytest.raises(SystemExit):
            toy.main([bad])
        assert reason in capsys.readouterr().err
    with pytest.raises(SystemExit):
        toy.main(["bc", "--steps", "10", "--every", "3"])
    assert "--every must divide --steps" in capsys.readouterr().err
    # The representation's fields go to the representation ReprValueDICE pre-trains.
    spec = toy.parse_run("reprdice:dual_steps=2:representation.steps=0:"
                         "representation.feature_dim=8:representation.hidden=16")
    assert spec.overrides == {"dual_steps": "2"}
    config = spec.representation_config()
    assert (config.steps, config.feature_dim, config.hidden) == (0, 8, (16,))
    assert toy.parse_run("reprdice").representation_config().steps == 50_000  # its default


def test_diagnose_policy_splits_the_error_by_step_and_hands_over_from_the_expert(
        tmp_path, tiny_expert_dataset, capsys):
    diagnose = _load_probe("diagnose_policy")

    class Zero:
        act_dim = 1

        def act(self, observations, deterministic=True, generator=None):
            return np.zeros((len(observations), 1), np.float32)

    # The error per span of steps, on an episode whose step t has action t / 100.
    actions = (np.arange(60, dtype=np.float32) / 100)[:, None]
    errors = diagnose.error_by_step(Zero(), [{"observations": np.zeros((61, 2)), "actions": actions}])
    squares = (np.arange(60) / 100) ** 2
    assert errors == pytest.approx({"t=0": 0.0, "t=1-9": squares[1:10].mean(),
                                    "t=10-49": squares[10:50].mean(), "t>=50": squares[50:].mean()})
    # The expert's actions for the first K calls, then the policy's.
    calls = []

    class Source(Zero):
        def __init__(self, name):
            self.name = name

        def act(self, observations, deterministic=True, generator=None):
            calls.append(self.name)
            return super().act(observations)

    switch = diagnose.HandoverPolicy(Source("expert"), Source("policy"), 2)
    for _ in range(4):
        switch.act(np.zeros((3, 2)))
    assert calls == ["expert", "expert", "policy", "policy"]

    from reprdice.training import ImitateOptions, train

    run = tmp_path / "bc"
    train(ImitateOptions(algo="bc", task="hopper", expert_dataset=str(tiny_expert_dataset),
                         steps=20, log_every=10, checkpoint_every=20, eval_every=0,
                         eval_episodes=1, algo_config={"hidden": "16,16"}), run)
    assert diagnose.run_env_options(run) is None  # hopper as it is
    assert diagnose.main([str(run), "--task", "hopper", "--handover", "0", "1000",
                          "--episodes", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    titles = [i for i, line in enumerate(lines) if line.startswith("action MSE")]
    assert len(titles) == 2 and "held-out" in lines[titles[0]]
    assert "the demonstrations it imitated" in lines[titles[1]]
    for title in titles:
        error_row = lines[title + 2].split()
        assert error_row[0] == str(run) and all(0.0 <= float(v) < 10.0 for v in error_row[1:])
    cells = lines[-1].replace("(", " ").replace(")", " ").split()[1:]
    (score_0, length_0), (score_all, length_all) = zip(cells[::2], cells[1::2])
    # With the expert acting all 1000 steps the episode is the expert's; 20 BC updates fall.
    assert float(length_all) == 1000 and float(score_all) > 80 > float(score_0)
    with pytest.raises(SystemExit):
        diagnose.main([str(run), "--task", "hopper", "--episodes", "21"])
    assert "--episodes must be between 1 and 20" in capsys.readouterr().err


def test_critic_probe_reads_the_critics_direction_and_gap_at_a_state():
    import math

    import torch
    from torch import nn

    from algo_support import build, tiny_data

    probe = _load_probe("critic_probe")
    learner = build("valuedice", tiny_data(auxiliary=False))
    table = learner.expert.table
    table.actions.zero_()
    table.actions[:, 0] = 0.2  # the expert plays (0.2, 0, 0) everywhere
    obs_dim = table.observations.shape[1]

    class ActionLinearQ(nn.Module):  # Q(s, a) = -a_0: the critic prefers smaller a_0
        def forward(self, pairs):
            return -pairs[:, obs_dim:obs_dim + 1]

    learner.q = ActionLinearQ()
    with torch.no_grad():
        for p in learner.actor.parameters():
            p.zero_()
        learner.actor.mean.bias[0] = math.atanh(0.6)  # the policy plays (0.6, 0, 0)
    (row,) = probe.probe_rows(learner, [3])
    # grad_a Q = (-1, 0, 0) and a_E - pi = (-0.4, 0, 0): the same direction; the gap is 0.4.
    assert row.row == 3 and row.gradient_norm == pytest.approx(1.0)
    assert row.cosine == pytest.approx(1.0) and row.gap == pytest.approx(0.4, rel=1e-5)
    assert row.action_error == pytest.approx(0.4 ** 2 / 3, rel=1e-5)
    # Q depends on actions only and the policy is the same everywhere, so x is the same on
    # every row: uniform weights, 1 on each row that leads to row 3 (its predecessor).
    leads = (table.next_observations == table.observations[3]).all(-1).sum().item()
    assert leads == 1 and row.weight == pytest.approx(1.0, rel=1e-4)
    assert probe.probe_rows(learner, [0])[0].weight == 0.0  # an episode's first state
    learner.q = lambda pairs: pairs[:, obs_dim:obs_dim + 1]  # the critic prefers larger a_0
    (row,) = probe.probe_rows(learner, [0])
    assert row.cosine == pytest.approx(-1.0) and row.gap == pytest.approx(-0.4, rel=1e-5)


def test_critic_probe_splits_the_reprdice_gap_into_its_feature_part():
    import torch

    from algo_support import build, tiny_data
    from reprdice.algos.repr_valuedice import repr_q

    probe = _load_probe("critic_probe")
    learner = build("reprdice", tiny_data(auxiliary=False))
    learner.update(learner.next_batch())
    table, tables = learner.expert.table, learner.tables
    with torch.no_grad():
        learner.omega.copy_(torch.randn_like(learner.omega))
        # Q on the expert rows as the update assembles it from its feature tables
        theta = torch.nn.functional.softplus(learner.theta_raw)
        f_values = learner.f(torch.cat([table.observations, table.actions], -1)).squeeze(-1)
        from_tables = repr_q(f_values, tables.phi @ learner.omega,
                             tables.mu @ theta + 1 - learner.config.gamma)
        torch.testing.assert_close(learner.q_values(table.observations, table.actions),
                                   from_tables)
        last = learner.f[-1]
        last.weight.zero_()  # f_xi = 0 (its last layer has no bias): the gap is phi^T omega's
        assert last.bias is None
    (row,) = probe.probe_rows(learner, [2])
    assert row.feature_gap is not None and row.feature_gap != 0.0
    assert row.gap == pytest.approx(row.feature_gap, rel=1e-5, abs=1e-6)
    with torch.no_grad():
        learner.omega.zero_()  # and now none of it
    assert probe.probe_rows(learner, [2])[0].feature_gap == 0.0
    assert "feat" in row.text()


def test_critic_probe_refuses_a_malformed_override(capsys):
    probe = _load_probe("critic_probe")
    with pytest.raises(SystemExit):
        probe.main(["--task", "hopper", "--set", "dual_steps"])
    assert "expected FIELD=VALUE" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        probe.main(["--task", "hopper", "--representation", "somewhere"])
    assert "--representation needs --algo reprdice" in capsys.readouterr().err
    for argv in (["--set-representation", "steps=10"],
                 ["--algo", "reprdice", "--representation", "somewhere",
                  "--set-representation", "steps=10"]):
        with pytest.raises(SystemExit):
            probe.main(["--task", "hopper", *argv])
        assert "--set-representation needs --algo reprdice without" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        probe.main(["--task", "hopper", "--algo", "reprdice", "--set-representation", "steps"])
    assert "--set-representation 'steps': expected FIELD=VALUE" in capsys.readouterr().err
    # A value the representation's config refuses is refused before any data is loaded.
    assert probe.main(["--task", "hopper", "--algo", "reprdice",
                       "--set-representation", "steps=-1"]) == 2
    assert "critic_probe: steps: must be at least 0, got -1" in capsys.readouterr().err


def test_diagnose_policy_reads_the_environment_a_run_trained_on(tmp_path):
    import json

    diagnose = _load_probe("diagnose_policy")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(
        {"run": {"task": "go2-walk", "dynamics": "real", "max_episode_steps": 50}}))
    assert diagnose.run_env_options(run) == {"dynamics": "real", "max_episode_steps": 50}
    (run / "config.json").write_text(json.dumps(
        {"run": {"task": "go2-walk", "env_options": {"dynamics": "real"}}}))
    assert diagnose.run_env_options(run) == {"dynamics": "real"}
    assert diagnose.run_env_options(tmp_path / "policy.pt") is None  # a bare policy file


def test_representation_actions_tables_each_setting_per_source(tmp_path, hopper_expert_file,
                                                               capsys):
    probe = _load_probe("representation_actions")
    tiny = "feature_dim=8,hidden=16,batch_size=32,holdout_fraction=0.2"
    assert probe.main(["--tasks", "hopper", "--steps", "20", "--counterfactuals", "2",
                       "--medium-factor", "2", "--expert-dataset", str(hopper_expert_file),
                       "--setting", f"paper={tiny}",
                       "--setting", f"cf={tiny},counterfactual_weight=0.1",
                       "--out", str(tmp_path / "out")]) == 0
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| hopper")]
    # "| hopper | setting | rows | c | a x4 | b | s |"
    rows = {(cells[1], cells[2]): cells for cells in (line.split(" | ") for line in table)}
    assert {("paper", "auxiliary"), ("paper", "expert"), ("cf", "auxiliary"),
            ("cf", "expert")} <= set(rows)
    auxiliary = rows[("cf", "auxiliary")]
    assert all(0.0 <= float(v) <= 1.0 for v in auxiliary[3:9])  # (c), (a) x4, (b)
    assert rows[("cf", "expert")][8] == "-"  # expert rows have no counterfactuals
    assert probe.main(["--setting", "=x"]) == 2


def test_critic_probe_summary_says_how_much_of_the_gap_phi_omega_carries():
    probe = _load_probe("critic_probe")
    rows = [probe.RowProbe(0, 0.1, 1.0, 0.5, 0.2, 1.0, 0.05),
            probe.RowProbe(1, 0.1, 1.0, 0.5, -0.1, 1.0, -0.02),
            probe.RowProbe(2, 0.1, 1.0, 0.5, 0.2, 1.0, 0.0)]
    text = probe.summary_text(rows, step=5000)
    # Gaps 0.2, -0.1, 0.2 (mean 0.1); phi^T omega's 0.05, -0.02, 0 (mean 0.01, a tenth).
    assert text == ("step 5000: 3 rows; critic prefers the expert's action on 0.67 of them, "
                    "mean gap 0.1000; phi^T omega: mean gap 0.0100 (0.10 of the critic's), "
                    "prefers the expert's action on 0.33")
