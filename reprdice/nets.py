"""Networks shared by every algorithm: MLPs, the tanh-Gaussian actor, the dynamics
representation phi(s,a), mu(s'), and helpers.

Kept in one place so BC, ValueDICE, ReprValueDICE, DemoDICE and DWBC use the same actor,
and the shipped SAC experts (exported from stable-baselines3) load into it unchanged.
"""

from __future__ import annotations

import contextlib
import functools
import math
import warnings
from collections.abc import Sequence

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
# Actions are squashed into (-1, 1); targets at exactly +-1 would have infinite atanh.
ACTION_CLIP = 1.0 - 1e-5


PRECISIONS = ("float32", "bfloat16")


def check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")


BFLOAT16_WITHOUT_HARDWARE = (
    "precision=bfloat16 on a CPU without bfloat16 matrix instructions (AVX-512 BF16 or AMX): "
    "its products are emulated, many times slower than float32; "
    "use precision=float32 on this machine")


@functools.cache
def cpu_has_bfloat16_matmul() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (oneDNN's own test; True
    when torch cannot say, so that nothing is reported on a guess)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return True


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager:
    """The region's matrix products in ``precision``.

    ``bfloat16`` runs them in bfloat16 with float32 accumulation (AMX tiles on recent x86
    CPUs, tensor cores on GPUs), several times faster than float32 for these sizes; parameters,
    optimiser states and the losses stay float32. ``float32`` changes nothing. On a CPU
    without bfloat16 instructions the products are emulated and far slower than float32, so
    that case warns (once per process).
    """
    check_precision(precision)
    if precision == "float32":
        return contextlib.nullcontext()
    device_type = torch.device(device).type
    if device_type == "cpu" and not cpu_has_bfloat16_matmul():
        _warn_bfloat16_emulated()
    return torch.autocast(device_type=device_type, dtype=torch.bfloat16)


@functools.cache
def _warn_bfloat16_emulated() -> None:
    # Cached: autocast runs every update, and one warning says it.
    warnings.warn(BFLOAT16_WITHOUT_HARDWARE, RuntimeWarning, stacklevel=3)


def flush_denormals() -> None:
    """Flush subnormal floats to zero in this process's CPU math (SSE3 FTZ/DAZ).

    Softplus heads push some features towards zero and their products into the subnormal
    range (below 1.2e-38), which x86 CPUs compute in microcode, many times slower than
    normal floats; values that small add nothing the losses can show.
    Process-wide, so it is called by the training entry points, not at import. No effect on
    GPUs.
    """
    torch.set_flush_denormal(True)


def default_device() -> torch.device:
    """CUDA when it is there, CPU otherwise."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int,
        activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """Linear-activation stack; ``out_dim=0`` ends after the last hidden layer."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        # ReLU in place on the Linear's fresh output: one (batch, width) tensor fewer to
        # allocate and write per layer (ValueDICE's update ran about 2% faster).
        layers += [nn.Linear(last, width),
                   activation(inplace=True) if activation is nn.ReLU else activation()]
        last = width
    if out_dim:
        layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class TanhGaussianActor(nn.Module):
    """pi(a|s) = tanh(N(mean(s), diag(exp(log_std(s)))^2)), the SAC / ValueDICE actor.

    ``trunk`` is an MLP of ``hidden`` ReLU layers shared by the mean and log-std heads.
    The deterministic action (used for evaluation) is ``tanh(mean)``. The log-std head's
    output is clamped into [log_std_min, log_std_max] (SB3's and SAC's convention), or with
    ``squash_log_std`` mapped there smoothly by tanh (the ValueDICE reference's actor): then
    an output of 0 means log-std -1.5 (std 0.22) instead of 0, and no gradient is cut.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256),
                 log_std_min: float = LOG_STD_MIN, log_std_max: float = LOG_STD_MAX,
                 squash_log_std: bool = False) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max
        self.squash_log_std = squash_log_std
        self.trunk = mlp(obs_dim, hidden, 0)
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Linear(hidden[-1], act_dim)

    def distribution_params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.trunk(obs)
        raw = self.log_std(features)
        if self.squash_log_std:
            span = self.log_std_max - self.log_std_min
            log_std = self.log_std_min + 0.5 * span * (torch.tanh(raw) + 1.0)
        else:
            log_std = raw.clamp(self.log_std_min, self.log_std_max)
        return self.mean(features), log_std

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mean(self.trunk(obs)))

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action and its log-probability (tanh change of variables)."""
        mean, log_std = self.distribution_params(obs)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        pre_tanh = mean + noise * log_std.exp()
        action = torch.tanh(pre_tanh)
        log_prob = _gaussian_log_prob(noise, log_std) - _tanh_log_det(pre_tanh)
        return action, log_prob

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s) for actions in [-1, 1] (clipped just inside to keep atanh finite)."""
        mean, log_std = self.distribution_params(obs)
        clipped = actions.clamp(-ACTION_CLIP, ACTION_CLIP)
        pre_tanh = torch.atanh(clipped)
        noise = (pre_tanh - mean) / log_std.exp()
        return _gaussian_log_prob(noise, log_std) - _tanh_log_det(pre_tanh)

    def config(self) -> dict:
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden": list(self.hidden),
                "log_std_min": self.log_std_min, "log_std_max": self.log_std_max,
                "squash_log_std": self.squash_log_std}


def _gaussian_log_prob(noise: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    return (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def _tanh_log_det(pre_tanh: torch.Tensor) -> torch.Tensor:
    # log(1 - tanh(x)^2) written stably: 2 (log 2 - x - softplus(-2x)).
    return (2.0 * (math.log(2.0) - pre_tanh - nn.functional.softplus(-2.0 * pre_tanh))).sum(-1)


class FeatureHead(nn.Module):
    """x -> softplus(MLP(x)) / sqrt(k): k non-negative features, or with ``positive=False``
    x -> MLP(x) / sqrt(k), k signed ones.

    Non-negative mu lets ReprValueDICE keep mu(s)^T theta + 1 - gamma > 0 by construction;
    with a non-negative phi too, phi^T mu (a density-ratio estimate) is >= 0 everywhere. A
    signed phi gives that up for features that can also subtract. The 1/sqrt(k) scale makes
    phi^T mu of order one at initialisation whatever k is, so the pre-training loss starts
    near its optimum scale instead of at ~k.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], feature_dim: int,
                 positive: bool = True) -> None:
        super().__init__()
        self.body = mlp(in_dim, hidden, feature_dim)
        self.scale = 1.0 / math.sqrt(feature_dim)
        self.positive = positive

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.unscaled(inputs) * self.scale

    def unscaled(self, inputs: torch.Tensor) -> torch.Tensor:
        """The features without the 1/sqrt(k): callers that only need a product with a
        vector fold the scale into that vector and save a pass over (batch, k)."""
        pre = self.body(inputs)
        return nn.functional.softplus(pre) if self.positive else pre

    def projected(self, inputs: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """``unscaled(inputs).float() @ weights``, (batch,), with a cheaper backward
        (:func:`softplus_projection`) for the softplus head."""
        if not self.positive:
            return _at_least_float32(self.body(inputs)) @ weights.float()
        return softplus_projection(self.body(inputs), weights)

    def head_gradient(self, pre: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """d(h(pre)^T w)/d(pre), (batch, k), for the head h (softplus or identity) at the
        body's outputs ``pre``: sigmoid(pre) * w, or w."""
        return torch.sigmoid(pre) * weights if self.positive else weights.expand_as(pre)


def _at_least_float32(tensor: torch.Tensor) -> torch.Tensor:
    # bfloat16 products (autocast) are reduced in float32; float64 stays float64.
    return tensor.to(torch.promote_types(tensor.dtype, torch.float32))


class _SoftplusProjection(torch.autograd.Function):
    # y = softplus(z) @ w. Autograd's own backward materialises the outer product dy w^T,
    # then softplus_backward recomputes exp(z) from z: two (batch, k) passes more than the
    # sigmoid(z) * w * dy written here. First-order only (nothing here needs more).
    @staticmethod
    def forward(ctx, pre: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        with torch.autocast(pre.device.type, enabled=False):  # a (batch, k) x (k,) product
            features = nn.functional.softplus(_at_least_float32(pre))
            weights = weights.to(features.dtype)
            ctx.save_for_backward(pre, features, weights)
            return features @ weights

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        pre, features, weights = ctx.saved_tensors
        grad_pre = grad_weights = None
        if ctx.needs_input_grad[0]:
            grad_pre = torch.sigmoid(_at_least_float32(pre)).mul_(weights).mul_(grad.unsqueeze(-1))
            grad_pre = grad_pre.to(pre.dtype)
        if ctx.needs_input_grad[1]:
            grad_weights = features.T @ grad
        return grad_pre, grad_weights


def softplus_projection(pre: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """softplus(pre) @ weights, at least in float32, for pre-activations (batch, k) and a (k,) vector:
    the value and first derivatives of the plain expression, in fewer passes over (batch, k)."""
    return _SoftplusProjection.apply(pre, weights)


class DynamicsRepresentation(nn.Module):
    """phi(s, a) and mu(s') in R^k with P(s'|s,a) ~ phi(s,a)^T mu(s') p_n(s') (paper eq. 9).

    States are normalised and carry the absorbing indicator as their last coordinate.
    """

    def __init__(self, obs_dim: int, act_dim: int, feature_dim: int,
                 hidden: Sequence[int] = (256, 256), signed_phi: bool = False) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.feature_dim, self.hidden, self.signed_phi = feature_dim, tuple(hidden), signed_phi
        self.phi_net = FeatureHead(obs_dim + act_dim, hidden, feature_dim, positive=not signed_phi)
        self.mu_net = FeatureHead(obs_dim, hidden, feature_dim)

    def phi(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.phi_net(torch.cat([observations, actions], -1))

    def mu(self, observations: torch.Tensor) -> torch.Tensor:
        return self.mu_net(observations)

    def config(self) -> dict:
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "feature_dim": self.feature_dim, "hidden": list(self.hidden),
                "signed_phi": self.signed_phi}


def orthogonal_init_(module: nn.Module, output_gain: float = 1.0) -> nn.Module:
    """Orthogonal weights and zero biases for every Linear layer (the Keras 'orthogonal'
    initialiser of the ValueDICE and DemoDICE reference code); the last layer gets
    ``output_gain``."""
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, gain=output_gain if i == len(linears) - 1 else 1.0)
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)
    return module


def reference_actor(obs_dim: int, act_dim: int, hidden: Sequence[int]) -> TanhGaussianActor:
    """The ValueDICE reference's actor: orthogonal weights (gain 1) and zero biases, the
    mean and log-std heads initialised as one orthogonal (2 act_dim, hidden) matrix (the
    reference's single output layer, split), and the log-std squashed by tanh into [-5, 2]."""
    actor = orthogonal_init_(TanhGaussianActor(obs_dim, act_dim, hidden, squash_log_std=True))
    with torch.no_grad():
        joint = nn.init.orthogonal_(torch.empty(2 * act_dim, actor.mean.in_features))
        actor.mean.weight.copy_(joint[:act_dim])
        actor.log_std.weight.copy_(joint[act_dim:])
    return actor


def make_actor(obs_dim: int, act_dim: int, hidden: Sequence[int], reference: bool) -> TanhGaussianActor:
    """:func:`reference_actor` when ``reference``, else a PyTorch-initialised clamped-log-std actor."""
    if reference:
        return reference_actor(obs_dim, act_dim, hidden)
    return TanhGaussianActor(obs_dim, act_dim, hidden)


def orthogonal_regularization(module: nn.Module) -> torch.Tensor:
    """Sum over every Linear layer's weight W of the squared off-diagonal entries of W W^T.

    The orthogonal regulariser of Brock et al. (2018) as ValueDICE applies it to its actor
    (output layers included): only correlations between different units are penalised.
    Computed per layer by :func:`off_diagonal_gram_penalty`.
    """
    terms = [off_diagonal_gram_penalty(layer.weight) for layer in module.modules()
             if isinstance(layer, nn.Linear) and layer.out_features > 1]
    assert terms, "module has no Linear layers"
    return torch.stack(terms).sum()


class _OffDiagonalGramPenalty(torch.autograd.Function):
    # R(W) = sum_{i != j} (w_i . w_j)^2 and dR/dW = 4 off(W W^T) W: the Gram matrix formed
    # once and reused by the backward, two matrix products in all against autograd's three.
    # A layer with more units than inputs (the first, 256 x 11) forms the small W^T W
    # instead: ||W W^T||_F = ||W^T W||_F, so R = ||W^T W||_F^2 - sum_i ||w_i||^4, where the
    # subtraction loses nothing, since such rows cannot be near orthogonal.
    @staticmethod
    def forward(ctx, weight: torch.Tensor) -> torch.Tensor:
        out_features, in_features = weight.shape
        ctx.small_gram = out_features > in_features
        if ctx.small_gram:
            gram = weight.T @ weight
            row_norms = weight.pow(2).sum(1)
            ctx.save_for_backward(weight, gram, row_norms)
            return _at_least_float32(gram).pow(2).sum() - row_norms.pow(2).sum()
        off_diagonal = weight @ weight.T
        off_diagonal.diagonal().zero_()
        ctx.save_for_backward(weight, off_diagonal)
        return _at_least_float32(off_diagonal).pow(2).sum()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        if ctx.small_gram:
            weight, gram, row_norms = ctx.saved_tensors
            product = weight @ gram.to(weight.dtype) - row_norms.unsqueeze(1) * weight
        else:
            weight, off_diagonal = ctx.saved_tensors
            product = off_diagonal.to(weight.dtype) @ weight
        return product.mul_(4.0 * grad)


def off_diagonal_gram_penalty(weight: torch.Tensor) -> torch.Tensor:
    """The squared off-diagonal entries of W W^T, summed, for one (out, in) weight matrix."""
    return _OffDiagonalGramPenalty.apply(weight)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.lerp_(s, tau)
