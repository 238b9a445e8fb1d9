"""What each run's action error on the go2-trot demonstrations is made of (first 5000
steps: five episodes): its size, bias and RMS per joint, the policy's std, how much of it a
lag explains, its lag-1 autocorrelation (first episode) and the observation features it
follows. Usage, from the repository root: PYTHONPATH=. python THIS_FILE RUN_DIR ..."""
import sys, numpy as np, torch
from reprdice.policies import ActorPolicy
from reprdice.data import load_dataset
t = load_dataset("runs/datasets/go2-trot/expert_real_17ep_seed0.npz").transitions()
obs, act = t.observations, t.actions
for run in sys.argv[1:]:
    p = ActorPolicy.load(run + "/policy.pt")
    x = p._inputs(obs[:5000])
    with torch.no_grad():
        mean, log_std = p.actor.distribution_params(x)
        det = torch.tanh(mean).numpy()
    err = det - act[:5000]
    print(run.split("/")[2], f"std median {log_std.exp().median():.4f} min {log_std.exp().min():.4f}",
          f"mse {np.mean(err**2):.2e}", "bias per joint", np.round(err.mean(0), 3), "rms per joint", np.round(np.sqrt((err**2).mean(0)), 3))
    # phase lag test: regress the error on the action's time derivative (central difference), within episodes
    da = np.zeros_like(act[:5000]); da[1:-1] = (act[2:5000+1][:4998] - act[:4998]) / 2
    ok = np.ones(5000, bool); ok[[0, 4999]] = False
    for k in range(1000, 5000, 1000): ok[[k - 1, k]] = False
    e, g = err[ok], da[ok]
    beta = (e * g).sum(0) / (g * g).sum(0)
    resid = e - beta * g
    print("   lag coef per joint (steps)", np.round(beta, 2), f"explained {1 - (resid**2).sum() / (e**2).sum():.2f}")
    e0 = err[:999]; e1 = err[1:1000]
    print("   lag-1 autocorr per joint", np.round((e0 * e1).sum(0) / np.sqrt((e0**2).sum(0) * (e1**2).sum(0)), 2))
    # which inputs does the error follow? |correlation| of joint 0's error with each normalised feature
    xn = x.numpy()[:5000]
    c = [abs(np.corrcoef(xn[:, j], err[:, 0])[0, 1]) if xn[:, j].std() > 0 else 0 for j in range(xn.shape[1])]
    print("   top obs features correlated with joint-0 error", np.argsort(c)[::-1][:6], np.round(np.sort(c)[::-1][:6], 2))
