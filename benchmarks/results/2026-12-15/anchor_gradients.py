"""Actor-gradient norms of -J and of the action anchor along a short go2-trot ReprValueDICE run."""
import sys, torch
from reprdice.algos.base import load_imitation_data
from reprdice.algos.repr_valuedice import ReprValueDICE, ReprValueDICEConfig
from reprdice.algos.dice import action_anchor
torch.set_num_threads(1)
rep = "runs/benchmarks/go2-trot-rvd-dual3-tel-gp01-s14/runs/reprdice-go2-trot-seed0/representation"
data = load_imitation_data("go2-trot", 17, "runs/datasets/go2-trot/expert_real_17ep_seed0.npz")
cfg = ReprValueDICEConfig(dual_steps=3, initial_states="telescoped", gradient_penalty_target=0.1)
L = ReprValueDICE.from_data(data, cfg, 0, torch.device("cpu"), representation=rep)
params = list(L.actor.parameters())
def norms():
    b = L.next_batch()
    obj, _, _, _ = L._losses(b, False, True)
    g1 = torch.autograd.grad(-obj, params, allow_unused=True)
    _, ex, _ = b
    anc = action_anchor(L.actor, ex.observations, ex.actions)
    g2 = torch.autograd.grad(anc, params, allow_unused=True)
    n1 = torch.sqrt(sum((g ** 2).sum() for g in g1 if g is not None)); n2 = torch.sqrt(sum((g ** 2).sum() for g in g2 if g is not None))
    cos = sum((a * b).sum() for a, b in zip(g1, g2) if a is not None and b is not None) / (n1 * n2)
    return float(n1), float(n2), float(anc), float(cos)
for step in range(int(sys.argv[1]) + 1):
    if step % 500 == 0:
        print(step, "dice %.3g  anchor %.3g  mse %.3g  cos(-gradJ, grad anchor) %.3f" % norms(), flush=True)
    L.update(L.next_batch())
