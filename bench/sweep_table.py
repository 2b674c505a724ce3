"""Markdown table of a folder of `gmmloco execute --json` results (r<N>.json + r<N>.args), one row per
run and a summary per settings line (runs differing only in --seed are grouped)::

    python bench/sweep_table.py DIR
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

COLS = ("goals_reached", "goals_total", "fell", "collisions", "step_obstacle_contacts", "base_pos_err_m", "mean_plan_seconds",
        "realtime_factor")


def main(folder: str) -> int:
    rows, groups = [], defaultdict(list)
    for args_file in sorted(Path(folder).glob("r*.args"), key=lambda p: int(p.stem[1:])):
        args = args_file.read_text().split(None, 1)[1].strip()
        try:
            res = json.loads(args_file.with_suffix(".json").read_text())
        except (OSError, ValueError):
            res = None
        rows.append((args, res))
        groups[re.sub(r"\s*--seed \d+", "", args)].append(res)
    print("| run | " + " | ".join(COLS) + " |")
    print("|" + " --- |" * (len(COLS) + 1))
    for args, res in rows:
        cells = ["failed"] * len(COLS) if res is None else [_fmt(res.get(c)) for c in COLS]
        print(f"| `{args}` | " + " | ".join(cells) + " |")
    print("\n| settings | runs | all goals | mean goals | runs with collisions | mean step contacts |")
    print("| --- | --- | --- | --- | --- | --- |")
    for args, res in groups.items():
        ok = [r for r in res if r]
        if not ok:
            print(f"| `{args}` | {len(res)} (all failed) | | | | |")
            continue
        allg = sum(r["goals_reached"] >= r["goals_total"] and not r["fell"] for r in ok)
        print(f"| `{args}` | {len(ok)} | {allg} | {sum(r['goals_reached'] for r in ok) / len(ok):.1f} | "
              f"{sum(r['collisions'] > 0 for r in ok)} | {sum(r['step_obstacle_contacts'] for r in ok) / len(ok):.0f} |")
    return 0


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
