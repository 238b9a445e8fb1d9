"""DemoDICE and DWBC losses against hand-computed values, and their data requirements."""

from __future__ import annotations

import math

import pytest
import torch

from algo_support import build, tiny_data
from reprdice.algos.demodice import discriminator_loss as demodice_discriminator_loss
from reprdice.algos.demodice import nu_loss, policy_weights
from reprdice.algos.dwbc import discriminator_loss as dwbc_discriminator_loss
from reprdice.algos.dwbc import policy_loss


def test_demodice_discriminator_loss_is_binary_cross_entropy():
    loss = demodice_discriminator_loss(torch.tensor([0.0, 2.0]), torch.tensor([-1.0]))
    sigmoid = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    expected = -(math.log(0.5) + math.log(sigmoid(2.0))) / 2 - math.log(1 - sigmoid(-1.0))
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_demodice_nu_loss_and_weights_match_hand_computation():
    advantage = torch.tensor([0.0, math.log(4.0)])
    loss = nu_loss(advantage, torch.tensor([2.0, 4.0]), alpha=1.0, gamma=0.5)
    # 2 log mean exp(A / 2) + 0.5 * 3 = 2 log((1 + 2) / 2) + 1.5.
    assert loss.item() == pytest.approx(2 * math.log(1.5) + 1.5, rel=1e-6)
    torch.testing.assert_close(policy_weights(advantage, alpha=1.0), torch.tensor([2 / 3, 4 / 3]))


def test_dwbc_pu_discriminator_loss_matches_hand_computation():
    d_expert, d_other = torch.tensor([0.8]), torch.tensor([0.25])
    pu = dwbc_discriminator_loss(d_expert, d_other, eta=0.5, pu_learning=True)
    expected = 0.5 * -math.log(0.8) - math.log(0.75) - 0.5 * -math.log(0.2)
    assert pu.item() == pytest.approx(expected, rel=1e-6)
    plain = dwbc_discriminator_loss(d_expert, d_other, eta=0.5, pu_learning=False)
    assert plain.item() == pytest.approx(-math.log(0.8) - math.log(0.75), rel=1e-6)


def test_dwbc_policy_loss_weights_match_the_paper():
    nll_expert, nll_other = torch.tensor([2.0]), torch.tensor([3.0])
    loss = policy_loss(nll_expert, nll_other, torch.tensor([0.5]), torch.tensor([0.75]),
                       alpha=7.5, eta=0.5)
    # 7.5 * 2 - 2 * 0.5 / 0.25 + 3 / 0.25
    assert loss.item() == pytest.approx(15.0 - 4.0 + 12.0, rel=1e-6)


def test_dwbc_refuses_to_run_without_auxiliary_data():
    with pytest.raises(ValueError, match="auxiliary"):
        build("dwbc", tiny_data(auxiliary=False))


def test_demodice_runs_on_expert_data_alone():
    learner = build("demodice", tiny_data(auxiliary=False))
    metrics = learner.update(learner.next_batch())
    assert all(torch.isfinite(v) for v in metrics.values())
