"""The shipped experts: SAC policies trained here and their medium-quality snapshots.

Weights live in ``weights/{task}_{quality}.pt`` (reprdice policy files, no
stable-baselines3 needed); ``manifest.json`` beside them records each policy's returns, the
reference of the normalised score (read by :mod:`reprdice.evaluation.reference_returns`).
``python -m reprdice.experts.build`` regenerates both from a SAC training directory.

The Go2 tasks ship no weights of their own: their expert is the stock controller
(:func:`reprdice.envs.go2.stock.stock_controller`, also reachable as the policy name
``stock``: the ONNX policy, or for ``go2-trot`` the model-based trot of
:mod:`reprdice.envs.go2.trot`), their medium policy the ONNX policy perturbed, and their
"weights" file its ONNX network.
"""

from __future__ import annotations

from pathlib import Path

from reprdice import envs
from reprdice.policies import ActorPolicy, Policy, RandomPolicy

QUALITIES = ("expert", "medium", "random")
POLICY_NAMES = (*QUALITIES, "stock")
"""Names of shipped policies; ``stock`` is the Go2 tasks' stock controller (their expert)."""
PACKAGE_DIR = Path(__file__).resolve().parent
WEIGHTS_DIR = PACKAGE_DIR / "weights"


def _is_go2(task: str) -> bool:
    return envs.get_spec(task).family == "go2"


def weights_path(task: str, quality: str) -> Path:
    """The file a policy's behaviour comes from (datasets record its sha256, so a cached
    dataset is regenerated when it changes)."""
    if _is_go2(task):
        from reprdice.envs.go2.stock import TROT_TASKS
        if task in TROT_TASKS and quality in ("expert", "stock"):
            # A model-based controller: its source file is its weights.
            from reprdice.envs.go2 import trot
            return Path(trot.__file__)
        from reprdice.envs.go2.model import PACKAGE_POLICY, package_file
        return package_file(PACKAGE_POLICY) or Path(f"<{PACKAGE_POLICY} not installed>")
    return WEIGHTS_DIR / f"{task}_{quality}.pt"


def available(task: str, quality: str) -> bool:
    return quality == "random" or weights_path(task, quality).exists()


def load_policy(task: str, quality: str, device: str = "cpu") -> Policy:
    """The shipped ``quality`` policy of ``task`` (``random`` needs no weights)."""
    spec = envs.get_spec(task)
    if quality == "stock" and spec.family != "go2":
        raise ValueError(f"the stock controller belongs to the Go2 tasks, not {task!r}")
    if quality not in POLICY_NAMES:
        raise ValueError(f"unknown quality {quality!r}; choose from {', '.join(QUALITIES)}")
    if quality == "random":
        return RandomPolicy(spec.act_dim)
    if spec.family == "go2":
        from reprdice.envs.go2.stock import NoisyStockController, stock_controller
        return NoisyStockController() if quality == "medium" else stock_controller(task)
    path = weights_path(task, quality)
    if not path.exists():
        raise FileNotFoundError(f"no shipped {quality} policy for task {task!r} ({path})")
    return ActorPolicy.load(path, device=device)
