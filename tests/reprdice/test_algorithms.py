"""The shared tester every registered algorithm passes: a tiny run with finite metrics and a
falling loss, same seed same metrics, exact resume from a state dict, and a saved policy that
acts like the live one."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from algo_support import LOSS_KEYS, TINY_CONFIGS, build, run, tiny_data
from reprdice.algos import ALGORITHMS
from reprdice.policies import ActorPolicy

NAMES = sorted(ALGORITHMS)


def test_every_registered_algorithm_is_tested():
    assert set(NAMES) == set(TINY_CONFIGS) == set(LOSS_KEYS) == {
        "bc", "valuedice", "reprdice", "demodice", "dwbc"}


@pytest.mark.parametrize("name", NAMES)
def test_tiny_run_has_finite_metrics_and_falling_loss(name):
    records = run(build(name, tiny_data()), 80)
    assert all(math.isfinite(v) for record in records for v in record.values())
    losses = [r[LOSS_KEYS[name]] for r in records]
    assert np.mean(losses[-15:]) < np.mean(losses[:15])


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_metrics_other_seed_other_metrics(name):
    data = tiny_data()
    first, again = run(build(name, data, seed=3), 4), run(build(name, data, seed=3), 4)
    assert first == again
    assert run(build(name, data, seed=4), 4) != first


@pytest.mark.parametrize("name", NAMES)
def test_state_dict_resumes_exactly(name, tmp_path):
    data = tiny_data()
    straight = run(build(name, data), 6)
    interrupted = build(name, data)
    run(interrupted, 3)
    torch.save(interrupted.state_dict(), tmp_path / "state.pt")
    resumed = build(name, data)
    resumed.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=False))
    assert run(resumed, 3) == straight[3:]


@pytest.mark.parametrize("name", NAMES)
def test_saved_policy_acts_like_the_live_one(name, tmp_path):
    learner = build(name, tiny_data())
    run(learner, 3)
    policy = learner.policy()
    policy.save(tmp_path / "policy.pt")
    loaded = ActorPolicy.load(tmp_path / "policy.pt")
    observations = np.random.default_rng(0).normal(size=(5, 11)).astype(np.float32)
    np.testing.assert_array_equal(policy.act(observations), loaded.act(observations))
    assert policy.act(observations).shape == (5, 3)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_bfloat16_matrix_products_give_finite_metrics_close_to_float32(name):
    data = tiny_data()
    extra = {"representation": {"precision": "bfloat16"}} if name == "reprdice" else {}
    low = run(build(name, data, precision="bfloat16", **extra), 5)
    full = run(build(name, data), 5)
    assert all(math.isfinite(v) for record in low for v in record.values())
    key = LOSS_KEYS[name]
    assert low[0][key] == pytest.approx(full[0][key], rel=0.05, abs=0.05)


@pytest.mark.parametrize("native", [True, False])
def test_bfloat16_warns_once_on_a_cpu_that_would_emulate_it(native, monkeypatch):
    import warnings

    from reprdice import nets
    monkeypatch.setattr(nets, "cpu_has_bfloat16_matmul", lambda: native)
    nets._warn_bfloat16_emulated.cache_clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            with nets.autocast("bfloat16", torch.device("cpu")):
                pass
        with nets.autocast("float32", torch.device("cpu")):
            pass
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert messages == ([] if native else [nets.BFLOAT16_WITHOUT_HARDWARE])
    nets._warn_bfloat16_emulated.cache_clear()


def test_config_mistakes_are_reported_when_the_config_is_built():
    from reprdice.algos import make_config
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict
    for bad in ({"negatives": "random"}, {"precision": "half"}):
        with pytest.raises(ValueError):
            from_dict(RepresentationConfig, bad)
    with pytest.raises(ValueError, match="precision: 'half' is not one of float32, bfloat16"):
        make_config("reprdice", {"precision": "half"})
    # A misspelt field is named with the field it most likely meant, and the known ones.
    with pytest.raises(ValueError, match=r"bc_wieght \(did you mean bc_weight\?\); known: gamma"):
        make_config("valuedice", {"bc_wieght": 1})
    with pytest.raises(ValueError, match=r"unknown BCConfig field\(s\): zzz; known"):
        make_config("bc", {"zzz": 1})
    # Hidden widths: at least one layer, each positive; only ReprValueDICE's f_xi may be
    # left out, and from the command line an empty value or "()" says so.
    for name, field in [("bc", "hidden"), ("dwbc", "hidden"), ("valuedice", "actor_hidden")]:
        with pytest.raises(ValueError, match=f"{field}: needs at least 1 item"):
            make_config(name, {field: ""})
        with pytest.raises(ValueError, match=f"{field}: every item must be at least 1"):
            make_config(name, {field: "64,0"})
    with pytest.raises(ValueError, match="hidden: needs at least 1 item"):
        from_dict(RepresentationConfig, {"hidden": "()"})
    assert make_config("reprdice", {"f_hidden": "()"}).f_hidden == ()
    assert make_config("reprdice", {"f_hidden": []}).f_hidden == ()
    assert make_config("reprdice", {"f_hidden": "64,32"}).f_hidden == (64, 32)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
@pytest.mark.parametrize("auxiliary", [False, True])
def test_initial_states_from_next_states_run_and_differ(name, auxiliary):
    data = tiny_data(auxiliary=auxiliary)
    reused = run(build(name, data, initial_states="next_states"), 5)
    assert all(math.isfinite(v) for record in reused for v in record.values())
    assert reused != run(build(name, data), 5)


# --- what `reprdice algos`, /api/algorithms and the launch form show of each config ---

def _described_configs():
    from reprdice.algos import REPRESENTATION, config_fields
    from reprdice.algos.representation import RepresentationConfig

    configs = {name: entry.config_cls for name, entry in ALGORITHMS.items()}
    configs[REPRESENTATION] = RepresentationConfig
    return [(name, cls, config_fields(name)) for name, cls in configs.items()]


@pytest.mark.parametrize("name, cls, fields", _described_configs(),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_every_config_field_is_described_with_its_real_default(name, cls, fields):
    import dataclasses

    declared = dataclasses.fields(cls)
    assert [f.name for f in fields] == [f.name for f in declared]  # declaration order
    defaults = cls()
    for field in fields:
        assert field.doc and "``" not in field.doc and ":func:" not in field.doc, field.name
        value = getattr(defaults, field.name)
        assert field.default == (list(value) if isinstance(value, tuple) else value), field.name
        assert field.type.split("[")[0] in ("int", "float", "bool", "str", "tuple"), field.type


@pytest.mark.parametrize("name, cls, fields", _described_configs(),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_every_offered_choice_is_accepted_and_nothing_else(name, cls, fields):
    from reprdice.config import from_dict

    with_choices = [f for f in fields if f.choices]
    for field in with_choices:
        for choice in field.choices:
            assert getattr(from_dict(cls, {field.name: choice}), field.name) == choice
        with pytest.raises(ValueError, match=field.name):
            from_dict(cls, {field.name: "no-such-choice"})
    if name in ("valuedice", "reprdice", "representation"):
        assert any(f.name.endswith("precision") for f in with_choices)


def test_attribute_docs_are_read_from_the_class_that_declares_them():
    from dataclasses import dataclass

    from reprdice.config import describe, option

    @dataclass(frozen=True)
    class Base:
        rate: float = 0.5
        """How fast, see :func:`somewhere` and ``rate``."""
        mode: str = option("a", choices=("a", "b"))
        """Which one (:func:`check_mode`)."""

    @dataclass(frozen=True)
    class Child(Base):
        width: tuple[int, ...] = (3, 4)
        """Widths."""
        undocumented: bool = False

    fields = {f.name: f for f in describe(Child)}
    assert fields["rate"].doc == "How fast, see somewhere and rate."
    assert fields["mode"].doc == "Which one." and fields["mode"].choices == ("a", "b")
    assert fields["width"].default == [3, 4] and fields["width"].type == "tuple[int, ...]"
    assert fields["undocumented"].doc == ""
    with pytest.raises(ValueError, match="not one of"):
        option("c", choices=("a", "b"))
