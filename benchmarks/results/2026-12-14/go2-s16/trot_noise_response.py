"""How much the stock trot's action moves when its observation gets a fresh draw of the
"real" variant's sensor noise (gyro 0.1 rad/s, gravity 0.02, joints 0.01 rad, joint
velocities 0.5 rad/s), on the go2-trot demonstrations' states."""
import numpy as np
from reprdice.data import load_dataset
from reprdice.envs.go2.env import ANGULAR_VELOCITY_SCALE, JOINT_VELOCITY_SCALE
from reprdice.envs.go2.trot import TrotController

t = load_dataset("runs/datasets/go2-trot/expert_real_17ep_seed0.npz").transitions()
obs, act = t.observations[:5000].astype(np.float64), t.actions[:5000]
ctrl = TrotController()
base = ctrl.act(obs)
print(f"stock action on the demonstration states against the demonstrated action: MSE {np.mean((base - act)**2):.2e}")
rng = np.random.default_rng(0)
sigma = np.zeros(obs.shape[1])
sigma[0:3] = 0.1 * ANGULAR_VELOCITY_SCALE
sigma[3:6] = 0.02
sigma[9:21] = 0.01
sigma[21:33] = 0.5 * JOINT_VELOCITY_SCALE
groups = {"all": slice(0, 33), "gyro": slice(0, 3), "gravity": slice(3, 6), "joints": slice(9, 21), "joint velocities": slice(21, 33)}
for name, sl in groups.items():
    s = np.zeros_like(sigma); s[sl] = sigma[sl]
    moved = ctrl.act(obs + rng.normal(size=obs.shape) * s) - base
    print(f"fresh {name} noise: action change MSE {np.mean(moved**2):.2e}, RMS per joint {np.round(np.sqrt((moved**2).mean(0)), 4)}")

import sys
from reprdice.policies import ActorPolicy
n = rng.normal(size=obs.shape) * sigma
expert_moved = ctrl.act(obs + n) - base
print("\nper policy, the same fresh noise draw (all sensors):")
for run in sys.argv[1:]:
    p = ActorPolicy.load(run + "/policy.pt")
    a0 = p.act(obs.astype(np.float32)); moved = p.act((obs + n).astype(np.float32)) - a0
    gain = (moved * expert_moved).sum() / (expert_moved ** 2).sum()
    resid = moved - gain * expert_moved
    print(f"{run.split('/')[2]:42s} error MSE {np.mean((a0 - act)**2):.2e}  action change MSE {np.mean(moved**2):.2e}  "
          f"gain on the stock response {gain:.2f}  (residual MSE {np.mean(resid**2):.2e})")
