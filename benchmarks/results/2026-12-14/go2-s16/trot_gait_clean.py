"""Gait of the stock trot and of imitators on the "real" dynamics without its sensor noise."""
import sys, time, numpy as np
from reprdice.evaluate import evaluate
from reprdice.envs.go2.dynamics import REAL, ObservationNoise
from reprdice.envs.go2.stock import stock_controller
from reprdice.policies import ActorPolicy

episodes = int(sys.argv[1])
clean = {"dynamics": REAL.with_(observation_noise=ObservationNoise())}
keys = ["base_height_cm", "air_time_pct", "front_force_pct", "lin_vel_error", "yaw_rate_error", "fell"]
policies = {"stock": stock_controller("go2-trot")}
for run in sys.argv[2:]:
    policies[run.split("/")[2]] = ActorPolicy.load(run + "/policy.pt")
stock = None
for name, policy in policies.items():
    t = time.time()
    result = evaluate(policy, "go2-trot", episodes=episodes, seed=0, env_options=clean)
    m = {k: np.array([e[k] for e in result.episode_metrics]) for k in keys}
    if stock is None:
        stock = m
    off = [abs(m[k].mean() - stock[k].mean()) / max(stock[k].std(), 1e-12) for k in keys[:3]]
    print(f"{name:42s} " + "  ".join(f"{k} {m[k].mean():.3f}±{m[k].std():.3f}" for k in keys)
          + f"  std off {np.round(off, 2)}  ({time.time() - t:.0f} s)", flush=True)
