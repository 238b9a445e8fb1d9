"""Go2 gait "std off" per training seed and pooled over seeds, from benchmark --out folders:
|method mean - stock mean| / stock std over the episodes of that seed (or of all the seeds
given, for the pooled row), each side on the same evaluation episodes' seeds.
Usage: python THIS_FILE TASK METHOD FOLDER...  (each folder's results.json)."""
import json, sys
import numpy as np

GAIT = ("base_height_cm", "air_time_pct", "front_force_pct")
task, method, folders = sys.argv[1], sys.argv[2], sys.argv[3:]
rows = []  # (seed, stock episodes, method episodes)
for folder in folders:
    r = json.load(open(f"{folder}/results.json"))
    seeds = r["seeds"][method][task]
    stock, mine = r["episodes"]["stock"][task], r["episodes"][method][task]
    per = len(mine) // len(seeds)
    assert len(stock) == len(mine) == per * len(seeds), folder
    rows += [(seed, stock[i * per:(i + 1) * per], mine[i * per:(i + 1) * per])
             for i, seed in enumerate(seeds)]
if len(rows) > 1:
    rows.append(("pooled", [e for r in rows for e in r[1]], [e for r in rows for e in r[2]]))
print(f"| {task}, {method} | " + " | ".join(f"{k} (std off)" for k in GAIT)
      + " | lin. vel. | yaw rate | falls |\n|---|---|---|---|---|---|---|")
for seed, stock, mine in rows:
    cells = []
    for k in GAIT:
        s, m = np.array([e[k] for e in stock]), np.array([e[k] for e in mine])
        cells.append(f"{m.mean() - s.mean():+.3f} ({abs(m.mean() - s.mean()) / s.std():.2f})")
    ratio = {k: np.mean([e[k] for e in mine]) / np.mean([e[k] for e in stock])
             for k in ("lin_vel_error", "yaw_rate_error")}
    print(f"| seed {seed} ({len(mine)} episodes) | " + " | ".join(cells)
          + f" | {ratio['lin_vel_error']:.2f}x | {ratio['yaw_rate_error']:.2f}x"
          + f" | {np.mean([e['fell'] for e in mine]):.2f} |")
