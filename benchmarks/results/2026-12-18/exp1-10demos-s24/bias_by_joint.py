"""Per-joint bias and RMS of each 10-demonstration Walker2d policy on held-out expert states (session 24)."""
import numpy as np, torch
from reprdice.algos.base import load_imitation_data
from reprdice.training.loop import action_references
from reprdice.policies import ActorPolicy
torch.set_num_threads(1)
G="runs/ablation/exp1-10demos-tel-gp01-dual3-lr1e-4-avg999/experiment1/walker2d"
data=load_imitation_data("walker2d",10)
refs=action_references(data)
obs,act=refs["eval/action_mse_held_out"]
for a in ("bc","valuedice","reprdice"):
    for s in (0,1):
        p=ActorPolicy.load(f"{G}/{a}/seed{s}/policy.pt")
        pred=p.act(obs[:3000], deterministic=True)
        err=pred-act[:3000]
        print(a,s,"bias",np.round(err.mean(0),3),"rms",np.round(np.sqrt((err**2).mean(0)),3), "|pred| sat", np.round((np.abs(pred)>0.99).mean(),3), "expert sat", np.round((np.abs(act[:3000])>0.99).mean(),3))
