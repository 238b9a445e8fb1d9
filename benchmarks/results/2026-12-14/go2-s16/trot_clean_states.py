"""The imitators' action error against the stock trot on states of a stock-trot episode on
the "real" dynamics with and without its sensor noise (1000 steps, 20 s)."""
import sys, numpy as np
from reprdice.envs.go2 import Go2Env
from reprdice.envs.go2.dynamics import REAL, ObservationNoise
from reprdice.envs.go2.trot import TICKS_PER_CYCLE, TrotController
from reprdice.policies import ActorPolicy

ctrl = TrotController()
def episode(dynamics, seed=123):
    env = Go2Env(command=(0.0, 0.0, 0.0), dynamics=dynamics, gait_clock_ticks=TICKS_PER_CYCLE)
    obs, _ = env.reset(seed=seed); states = []
    for _ in range(1000):
        states.append(obs); a = ctrl.act(obs)[0]
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc: break
    return np.array(states, np.float32)
sets = {"real": episode(REAL), "real without sensor noise": episode(REAL.with_(observation_noise=ObservationNoise()))}
for name, states in sets.items():
    expert = ctrl.act(states.astype(np.float64))
    row = [f"{name} ({len(states)} steps)"]
    for run in sys.argv[1:]:
        p = ActorPolicy.load(run + "/policy.pt")
        row.append(f"{run.split('/')[2]} {np.mean((p.act(states) - expert)**2):.2e}")
    print(" | ".join(row))
