"""Pool Go2 benchmark episodes of several --out folders: per task and over the three tasks
(the paper's table averages over trot, walk and turn). std off = |mean - stock mean| / stock std."""
import json, sys
import numpy as np
GAIT = ("base_height_cm", "air_time_pct", "front_force_pct")
episodes = {}
for folder in sys.argv[1:]:
    r = json.load(open(f"{folder}/results.json"))
    for method, per_task in r["episodes"].items():
        for task, eps in per_task.items():
            episodes.setdefault(method, {}).setdefault(task, []).extend(eps)
tasks = ["go2-trot", "go2-walk", "go2-turn"]
for scope in tasks + ["all three"]:
    pick = lambda m: [e for t in (tasks if scope == "all three" else [scope]) for e in episodes[m].get(t, [])]
    stock = pick("stock")
    if not stock:
        continue
    for method in episodes:
        if method == "stock":
            continue
        eps = pick(method)
        if not eps:
            continue
        cells = []
        for k in GAIT:
            s = np.array([e[k] for e in stock]); m = np.array([e[k] for e in eps])
            cells.append(f"{m.mean():.3f} ({abs(m.mean() - s.mean()) / s.std():.2f}; stock {s.mean():.3f} ± {s.std():.3f})")
        for k in ("lin_vel_error", "yaw_rate_error"):
            cells.append(f"{np.mean([e[k] for e in eps]) / np.mean([e[k] for e in stock]):.2f}x")
        cells.append(f"{np.mean([e['fell'] for e in eps]):.2f}")
        print(f"| {scope} | {method} ({len(eps)} ep.) | " + " | ".join(cells) + " |")
