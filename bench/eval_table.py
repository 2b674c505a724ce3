"""One markdown table row per `gmmloco eval` artifact: the baseline table of the eval issue (success with
its 95 % Wilson interval, mean goals, collision / hole-contact / fall rates, plan p50/p95, real-time factor).

    python bench/eval_table.py runs/eval-*.h5

The last column says which hole count a row's records carry: "touching" (a foot touching the floor in a
hole, the success criterion since 2026-12-17 late) or "label" (records written before it: the policy's
contact label, a foot within 1 cm of the floor; such a row's success can only be lower than with the
current count). The hole-contact column gives, in brackets, the runs whose followed reference itself had a
stance in a hole (`reference_hole_rate`: plan-caused; the rest are tracking-caused), "-" for artifacts
written before that count.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stages.eval.report import _f, _pct  # noqa: E402  (the eval summary's number formats)
from stages.eval.store import read_evaluation  # noqa: E402

HEADER = ("| scenario | mode | VAE | delay | seeds | success | 95 % interval | goals visited (of) | collision runs | "
          "hole-contact runs (reference) | falls | plan p50 / p95 | RTF | hole count | --set |")
#: MPC rows give the replans' times (each run's first, full plan left out), open-loop rows the one plan's;
#: RTF is simulated over wall time of the runs (open loop: the execution only, after its plan)


def seeds_text(seeds: list[int]) -> str:
    """[0, 1, 2, 3, 7] -> '0-3,7'."""
    out, run = [], []
    for s in sorted(seeds):
        if run and s == run[-1] + 1:
            run.append(s)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [s]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


def row(path: str | Path) -> str:
    ev = read_evaluation(path)
    agg, st, recs = ev["aggregate"], ev["settings"], ev["records"]
    lo, hi = agg["success_ci95"]
    mode = agg["mode"]
    scenario = recs[0]["metrics"].get("scenario", "?") if recs else "?"
    vae = Path(st.get("vae") or "default").stem
    delay = st.get("delay", "-") if mode == "mpc" else "-"
    key = "replan_seconds" if mode == "mpc" and agg.get("replan_seconds_p50") is not None else "plan_seconds"
    ref = agg.get("reference_hole_rate")  # runs whose followed plan had a stance in a hole (None: older artifacts)
    # which hole count the records carry: touching (with the near count beside it) or the older label count
    count = "touching" if all("step_obstacle_near_contacts" in r["metrics"] for r in recs) else "label"
    return (f"| {scenario} | {mode} | {vae} | {delay} | {seeds_text([r['seed'] for r in recs])} | "
            f"{agg['successes']}/{agg['runs']} ({_pct(agg['success_rate'])}) | {_pct(lo)} - {_pct(hi)} | "
            f"{_f(agg['mean_goals_visited'])} ({_f(agg['goals_total'])}) | {_pct(agg['collision_rate'])} | "
            f"{_pct(agg['hole_contact_rate'])} ({_pct(ref)}) | {_pct(agg['fall_rate'])} | "
            f"{_f(agg[key + '_p50'], '{:.3g} s')} / {_f(agg[key + '_p95'], '{:.3g} s')} | "
            f"{_f(agg.get('realtime_factor_total'), '{:.2f}')} | {count} | {' '.join(st.get('sets') or []) or '-'} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", help="evaluation artifacts (gmmloco eval --out)")
    args = ap.parse_args(argv)
    print(HEADER)
    print("|" + " --- |" * HEADER.count(" | ") + " --- |")
    for p in args.evals:
        print(row(p))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
