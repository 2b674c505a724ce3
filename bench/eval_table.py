"""One markdown table row per `gmmloco eval` artifact: the baseline table of the eval issue (success with
its 95 % Wilson interval, mean goals, collision / hole-contact / fall rates, plan p50/p95, real-time factor).

    python bench/eval_table.py runs/eval-*.h5

The rows are :func:`stages.eval.results.detail_row` (the detailed table of docs/eval.md, which
``python bench/results_table.py`` keeps up to date from the committed summaries). The "hole count" column
says which hole count a row's records carry: "touching" (a foot touching the floor in a hole, the
success criterion since 2026-12-17 late) or "label" (records written before it: the policy's contact
label, a foot within 1 cm of the floor; such a row's success can only be lower than with the current
count). The hole-contact column gives, in brackets, the runs whose followed reference itself had a stance
in a hole (`reference_hole_rate`: plan-caused; the rest are tracking-caused), "-" for artifacts written
before that count.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stages.eval import results  # noqa: E402


def row(path: str | Path) -> str:
    return results.detail_row(results.summary(path))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", help="evaluation artifacts (gmmloco eval --out)")
    args = ap.parse_args(argv)
    print(results.detail_table([(Path(p), results.summary(p)) for p in args.evals]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
