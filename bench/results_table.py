"""The result tables of the README and docs/eval.md, generated from eval summaries (never typed).

    python bench/results_table.py export runs/eval-slalom-mpc.h5 [...]   # -> docs/results/eval-slalom-mpc.json
    python bench/results_table.py update                                 # rewrite the tables from docs/results/
    python bench/results_table.py check                                  # exit 1 if a table differs (CI test)
    python bench/results_table.py table [--detail] [PATH ...]            # print a table

``export`` turns evaluation artifacts (``gmmloco eval --out``) into compact summaries (their provenance,
settings, aggregate and one entry per run: :mod:`stages.eval.results`) under ``--dir`` (docs/results);
an existing summary is replaced only with ``--force``. ``update`` / ``check`` work on the table blocks
(``<!-- results:begin -->`` ... ``<!-- results:end -->``, ``results-detail``) of README.md and docs/*.md,
built from every summary in ``--dir``. Bad input: one line on stderr, exit 2 (usage) or 3 (an artifact or
summary that cannot be read).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.errors import GmmlocoError  # noqa: E402
from stages.eval import results  # noqa: E402

RESULTS = ROOT / "docs" / "results"


def markdown_files(root: Path = ROOT) -> list[Path]:
    """README.md and docs/*.md that hold a table block."""
    files = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    return [p for p in files if p.is_file() and results.has_blocks(p.read_text())]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    ex = sub.add_parser("export", help="evaluation artifacts -> summaries")
    ex.add_argument("evals", nargs="+", type=Path)
    ex.add_argument("--dir", type=Path, default=RESULTS)
    ex.add_argument("--force", action="store_true", help="replace existing summaries")
    for verb in ("update", "check"):
        p = sub.add_parser(verb, help=f"{verb} the table blocks of README.md and docs/*.md")
        p.add_argument("--dir", type=Path, default=RESULTS)
    tb = sub.add_parser("table", help="print a table")
    tb.add_argument("paths", nargs="*", type=Path, help="summaries, artifacts or folders [docs/results]")
    tb.add_argument("--detail", action="store_true", help="the detailed table (rates, plan times, RTF)")
    args = ap.parse_args(argv)
    try:
        if args.verb == "export":
            for p in args.evals:
                print(results.write_summary(results.summary(p), args.dir / f"{p.stem}.json", force=args.force))
            return 0
        if args.verb == "table":
            docs = results.summaries(args.paths or [RESULTS])
            print((results.detail_table if args.detail else results.short_table)(docs, relative_to=Path.cwd()))
            return 0
        docs = results.summaries([args.dir])
        files = markdown_files()
        if args.verb == "check":
            stale = results.stale_blocks(files, docs)
            for p in stale:
                print(f"{p.relative_to(ROOT)}: its result table differs from {args.dir}; run python bench/results_table.py update",
                      file=sys.stderr)
            return 1 if stale else 0
        for p in results.update_blocks(files, docs):
            print(f"updated {p.relative_to(ROOT)}")
        return 0
    except GmmlocoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    raise SystemExit(main())
