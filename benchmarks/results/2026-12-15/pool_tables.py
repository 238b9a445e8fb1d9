"""Pool Go2 gait metrics over training seeds from the benchmark's ``table.md`` files alone
(session 20: the per-episode ``results.json`` of sessions 1-19 were git-ignored and are gone).

Each table's check lines give, per gait metric, the method's mean, the stock mean and the
stock std over that seed's 20 episodes, to three decimals. With the same number of episodes
per seed, the pooled mean is the mean of the seeds' means, and the pooled stock variance is
the mean of the seeds' variances plus the variance of their means (population form, as the
benchmark's own std). Rounding to three decimals moves a pooled "std off" by well under 0.05
for go2-walk and go2-turn (stock std 0.06-0.5); on go2-trot (stock height std 0.005 cm) it
does not hold, so use ``go2_std_off.py`` on ``results.json`` there.

Usage: python THIS_FILE TABLE.md...  (one table per seed, one task and method each)."""
import re
import sys

import numpy as np

# Tables before session 20 checked ReprValueDICE only and did not name it on these lines.
CHECK = re.compile(r"- (go2-\w+): (?:(ReprValueDICE|ValueDICE|BC) )?(.+?): "
                   r"\|([-\d.]+) - ([-\d.]+)\| = [\d.]+ (?:<=|>) stock std ([\d.]+)")
rows: dict[tuple[str, str, str], list[tuple[float, float, float]]] = {}
for path in sys.argv[1:]:
    for task, method, metric, mine, stock, std in CHECK.findall(open(path).read()):
        rows.setdefault((task, method or "ReprValueDICE", metric), []).append(
            (float(mine), float(stock), float(std)))
for (task, method, metric), seeds in rows.items():
    mine, stock, std = (np.array(column) for column in zip(*seeds))
    pooled_std = np.sqrt(np.mean(std ** 2) + np.var(stock))
    per_seed = " / ".join(f"{abs(m - s) / d:.2f}" for m, s, d in seeds)
    print(f"| {task} | {method} | {metric} | {len(seeds)} seeds: {per_seed} | pooled {mine.mean():.3f} "
          f"vs stock {stock.mean():.3f} ± {pooled_std:.3f}: "
          f"{abs(mine.mean() - stock.mean()) / pooled_std:.2f} std off |")
