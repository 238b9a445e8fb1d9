"""Question: where a DICE actor fails to imitate a demonstration state, is its critic wrong,
or is the actor not given (or not taking) the step its critic shows it? And for
ReprValueDICE, how much of the critic's preference among actions does phi^T omega carry?

    python lab/critic_probe.py --task walker2d
    python lab/critic_probe.py --task walker2d --set gradient_penalty_target=0.1 \
        --set initial_states=telescoped --rows 0 5 500
    python lab/critic_probe.py --task walker2d --algo reprdice --representation DIR

Trains the learner (``--algo``, ValueDICE by default) on the task's first expert
demonstration (``--set FIELD=VALUE`` changes its config; ReprValueDICE reuses the
representation artifact ``--representation`` or pre-trains one inline, whose config
``--set-representation FIELD=VALUE`` changes) and, at each
checkpoint, for each demonstration row t (``--rows``: t = 0 is the episode's first state)
prints:

- ``err``: the squared error of the actor's mean action against the expert's, per dimension;
- ``|g|``: the norm of grad_a Q(s_t, a) at the actor's action, the step the actor is given;
- ``cos``: the cosine between that gradient and a_E - pi(s_t), where +1 means the critic
  points the actor straight at the expert's action;
- ``gap``: Q(s_t, a_E) - Q(s_t, pi(s_t)), how much better the critic rates the expert's action;
  for ReprValueDICE also ``feat``, the same gap in phi(s, a)^T omega alone (the part of Q
  that the representation carries; the rest is f_xi's, since the log term depends on s only);
- ``w``: N times the exp term's softmax weight on the rows whose next state is s_t (1 for a
  uniform weight, 0 for an episode's first state). The actor's gradient at s_t has weight
  (1 - gamma) / N from the initial term plus gamma w / N from the exp term, so a state where
  the policy is worse (lower Q(s_t, pi(s_t)), lower x) gets exponentially less of it.

The actor probed is the one the updates train: with ``actor_average`` it is the iterate, not
the average that the evaluations roll out.

A critic that is right (cos near 1, gap > 0) while ``err`` stays put says that the actor does
not get, or does not take, the step it is shown. What the probe found is on
docs/findings.md.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import torch


ALGOS = {"valuedice": "ValueDICE", "reprdice": "ReprValueDICE"}


@dataclass(frozen=True)
class RowProbe:
    row: int
    action_error: float
    gradient_norm: float
    cosine: float
    gap: float
    weight: float
    feature_gap: float | None = None

    def text(self) -> str:
        feature = "" if self.feature_gap is None else f" feat {self.feature_gap:+.3f}"
        return (f"t={self.row}: err {self.action_error:.3f} |g| {self.gradient_norm:.2f} "
                f"cos {self.cosine:+.2f} gap {self.gap:+.3f}{feature} w {self.weight:.2f}")


def exp_term_weights(learner) -> torch.Tensor:
    """N times the softmax weight of every expert row in the exp term, over the whole table,
    at the actor's mean actions on the next states."""
    table, gamma = learner.expert.table, learner.config.gamma
    with torch.no_grad():
        next_actions = learner.actor.deterministic(table.next_observations)
        q_next = learner.q_values(table.next_observations, next_actions)
        q_expert = learner.q_values(table.observations, table.actions)
        return torch.softmax(gamma * q_next - q_expert, 0) * len(q_next)


def probe_rows(learner, rows: list[int]) -> list[RowProbe]:
    """:class:`RowProbe` of ``learner`` (a ValueDICE or ReprValueDICE) at rows of its
    expert table."""
    table = learner.expert.table
    weights = exp_term_weights(learner)
    probes = []
    for row in rows:
        state, expert_action = table.observations[row:row + 1], table.actions[row:row + 1]
        with torch.no_grad():
            policy_action = learner.actor.deterministic(state)
        action = policy_action.clone().requires_grad_(True)
        q_policy = learner.q_values(state, action).sum()
        (gradient,) = torch.autograd.grad(q_policy, action)
        with torch.no_grad():
            q_expert = learner.q_values(state, expert_action).sum()
            feature_gap = None
            if hasattr(learner, "feature_values"):  # ReprValueDICE: phi^T omega's share
                feature_gap = (learner.feature_values(state, expert_action)
                               - learner.feature_values(state, policy_action)).item()
        towards = expert_action - policy_action
        cosine = (gradient * towards).sum() / (gradient.norm() * towards.norm()).clamp_min(1e-12)
        leads_here = (table.next_observations == state).all(-1)
        probes.append(RowProbe(row, towards.pow(2).mean().item(), gradient.norm().item(),
                               cosine.item(), (q_expert - q_policy).item(),
                               weights[leads_here].sum().item(), feature_gap))
    return probes


def summary_text(probes: list[RowProbe], step: int) -> str:
    """Over all probed rows: how often the critic prefers the expert's action to the
    policy's (gap > 0), the mean gap, and for ReprValueDICE the part phi^T omega carries
    (its mean gap, and how often it alone prefers the expert's action)."""
    gaps = torch.tensor([p.gap for p in probes])
    text = (f"step {step}: {len(probes)} rows; critic prefers the expert's action on "
            f"{(gaps > 0).float().mean():.2f} of them, mean gap {gaps.mean():.4f}")
    if probes and probes[0].feature_gap is not None:
        features = torch.tensor([p.feature_gap for p in probes])
        text += (f"; phi^T omega: mean gap {features.mean():.4f} "
                 f"({features.mean() / gaps.mean():.2f} of the critic's), prefers the expert's "
                 f"action on {(features > 0).float().mean():.2f}")
    return text


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="valuedice")
    parser.add_argument("--representation", default=None, metavar="DIR",
                        help="ReprValueDICE: a representation artifact to reuse")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="FIELD=VALUE", help="a config field of --algo (repeatable)")
    parser.add_argument("--set-representation", action="append", default=[],
                        metavar="FIELD=VALUE",
                        help="ReprValueDICE without --representation: a config field of the "
                             "representation it pre-trains (repeatable; the fields: reprdice "
                             "algos representation)")
    parser.add_argument("--rows", type=int, nargs="+", default=[0, 5, 500],
                        help="demonstration rows to probe (0: the first state)")
    parser.add_argument("--checkpoint", default=None, metavar="FILE",
                        help="probe the critic of a run's checkpoint.pt (the run's --set and "
                             "--representation must be given) instead of training one; prints "
                             "the rows' summary once")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for flag, items in (("--set", args.overrides),
                        ("--set-representation", args.set_representation)):
        for text in items:
            if "=" not in text:
                parser.error(f"{flag} {text!r}: expected FIELD=VALUE")
    if args.steps < 1 or args.every < 1:
        parser.error("--steps and --every must be >= 1")
    if args.representation is not None and args.algo != "reprdice":
        parser.error("--representation needs --algo reprdice")
    if args.set_representation and (args.algo != "reprdice" or args.representation is not None):
        parser.error("--set-representation needs --algo reprdice without --representation")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from reprdice.algos import make_config
    from reprdice.algos.base import load_imitation_data
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict, parse_assignments
    from reprdice.training.loop import build_learner

    try:
        config = make_config(args.algo, parse_assignments(args.overrides))
        representation_config = from_dict(RepresentationConfig,
                                          parse_assignments(args.set_representation))
        data = load_imitation_data(args.task, 1)
        learner = build_learner(args.algo, data, config, args.seed, torch.device("cpu"),
                                args.representation, representation_config)
    except (ValueError, TypeError, FileNotFoundError) as error:
        print(f"critic_probe: {error}", file=sys.stderr)
        return 2
    rows = [r for r in args.rows if 0 <= r < len(learner.expert)]
    if len(rows) < len(args.rows):
        print(f"critic_probe: rows beyond the demonstration's {len(learner.expert)} dropped",
              file=sys.stderr)
    if args.checkpoint is not None:
        state = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
        learner.load_state_dict(state["learner"])
        print(summary_text(probe_rows(learner, list(range(len(learner.expert))))
                           , int(state["step"])))
        return 0
    settings = [*args.overrides, *(f"representation.{t}" for t in args.set_representation)]
    print(f"{ALGOS[args.algo]} on {args.task}, one demonstration, "
          f"{' '.join(settings) or 'defaults'}")
    for step in range(1, args.steps + 1):
        learner.update(learner.next_batch())
        if step % args.every == 0:
            print(f"{step:6d}  " + " | ".join(p.text() for p in probe_rows(learner, rows)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
