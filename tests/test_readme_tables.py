"""The result tables of the README and docs are generated from the committed eval summaries
(docs/results/, made from `gmmloco eval` artifacts by bench/results_table.py), not typed: this checks them
without running an eval, and checks the generator on a small evaluation artifact."""

import json
import os
import re
import shlex
from pathlib import Path

import pytest

from stages import artifact
from stages.errors import ArtifactError
from stages.eval import results
from stages.eval.aggregate import summarise
from stages.eval.store import write_evaluation

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    import importlib.util

    spec = importlib.util.spec_from_file_location("results_table", ROOT / "bench" / "results_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_readme_and_docs_tables_match_the_committed_summaries():
    docs = results.summaries([ROOT / "docs" / "results"])
    files = _bench().markdown_files()
    assert ROOT / "README.md" in files and ROOT / "docs" / "eval.md" in files
    assert results.stale_blocks(files, docs) == [], "run python bench/results_table.py update"
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- results:begin")[1].split("<!-- results:end -->")[0]
    links = re.findall(r"\]\((docs/results/[^)]+\.json)\)", block)
    assert len(links) == len(docs) and all((ROOT / p).is_file() for p in links)  # every row names its summary


def test_the_readme_test_command_is_the_one_ci_runs():
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.startswith("python -m pytest")]
    assert ci == ['python -m pytest -q -n 2 --dist loadfile -m "not full"']
    assert f"```bash\n{ci[0]}\n```" in (ROOT / "README.md").read_text()


def _record(seed, ok, **metrics):
    m = {"scenario": "Slalom", "mode": "mpc", "duration_s": 45.0, "goals_total": 6, "goals_visited": 6 if ok else 4,
         "goals_reached": 7 if ok else 4, "laps": 1 if ok else 0, "wrap_around_goals": 1 if ok else 0, "fell": False,
         "collision_steps": 0, "step_obstacle_contacts": 0, "step_obstacle_near_contacts": 0, "reference_hole_steps": 0,
         "time_all_goals_s": 36.0 if ok else None, "plan_seconds": [10.0, 0.7, 0.8], "wall_seconds": 60.0, **metrics}
    return {"seed": seed, "key": str(seed), "start": "standing", "scenario": {}, "success": ok,
            "failures": [] if ok else ["goals 4/6"], "metrics": m, "base_xy": [], "collision_xy": [], "hole_xy": [],
            "inputs": {"policy": "artifacts/policy.h5", "vae": "artifacts/vae-ar-nocontact.h5"}, "device": "cpu"}


@pytest.fixture
def evaluation(tmp_path):
    recs = [_record(100, True), _record(101, False), _record(102, True)]
    command = f"gmmloco eval --scenario slalom --mpc --seeds 100-102 --out {tmp_path / 'ev.h5'} --json"
    manifest = artifact.make_manifest("evaluation", config={"mode": "mpc"}, seed=100, command=command)
    settings = {"mode": "mpc", "delay": "15", "sets": [], "vae": None}
    path = tmp_path / "eval-slalom-mpc.h5"
    write_evaluation(path, manifest, recs, summarise(recs, "mpc"), settings=settings, fingerprint="f",
                     target={"kind": "scenario", "scenario": {"name": "Slalom"}})
    return path


def test_a_summary_row_says_what_its_runs_say_with_their_provenance(evaluation, tmp_path):
    doc = results.summary(evaluation)
    assert doc["runs"][0]["goals"] == "6/6, laps 1 (+1 wrap-around)" and doc["runs"][1]["failures"] == ["goals 4/6"]
    assert doc["source"]["sha256"] == artifact.sha256_file(evaluation) and doc["machine"]["run_devices"] == ["cpu"]
    cpu = f"{os.cpu_count()}-core CPU" + (f" ({doc['machine']['cpu_model']})" if doc["machine"]["cpu_model"] else "")
    row = results.short_row(doc, tmp_path / "docs" / "results" / "x.json", relative_to=tmp_path)
    # 2 of 3, Wilson 95 %: 0.21-0.94 (worked out by hand); the command without --out / --json
    assert row == (f"| slalom | MPC, delay 15 | AR (no contact) | [**2/3** (21-94 %)](docs/results/x.json) | 100-102 | {cpu} | "
                   f"{doc['created_at'][:10]} | `gmmloco eval --scenario slalom --mpc --seeds 100-102` |")
    detail = results.detail_row(doc)
    assert detail.startswith("| slalom | MPC, delay 15 | AR (no contact) | 100-102 | 2/3 (67 %) | 21 % - 94 % |")
    assert "| 0.75 s / 0.8 s |" in detail  # the replans' times: each run's first plan left out
    assert results.seeds_text([3, 0, 1, 2, 7, 9, 10]) == "0-3,7,9-10"
    assert results.command_text({"command": shlex.join(["gmmloco", "eval", "--out=x.h5", "--set", "a=1", "-q"])}) == \
        "gmmloco eval --set a=1"


def test_export_update_and_check(evaluation, tmp_path, capsys):
    bench = _bench()
    out = tmp_path / "results"
    assert bench.main(["export", str(evaluation), "--dir", str(out)]) == 0
    summary = out / "eval-slalom-mpc.json"
    assert results.load(summary) == json.loads(json.dumps(results.summary(evaluation)))
    assert bench.main(["export", str(evaluation), "--dir", str(out)]) == 2  # exists: --force
    assert "--force" in capsys.readouterr().err
    md = tmp_path / "page.md"
    md.write_text("# page\n<!-- results:begin (generated) -->\nold\n<!-- results:end -->\nafter\n")
    docs = results.summaries([out])
    assert results.stale_blocks([md], docs) == [md]
    assert results.update_blocks([md], docs) == [md] and results.stale_blocks([md], docs) == []
    text = md.read_text()
    assert "old" not in text and "](results/eval-slalom-mpc.json)" in text and text.endswith("<!-- results:end -->\nafter\n")
    assert bench.main(["table", str(out)]) == 0 and "**2/3**" in capsys.readouterr().out


def test_summaries_that_disagree_or_are_not_summaries_are_refused(evaluation, tmp_path, capsys):
    doc = results.summary(evaluation)
    doc["aggregate"]["successes"] = 3  # a hand-edited count
    with pytest.raises(ArtifactError, match="its runs give 2/3 successes"):
        results.short_row(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ArtifactError, match="not an eval summary"):
        results.load(bad)
    assert _bench().main(["table", str(bad)]) == 3
    assert _bench().main(["table", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 1  # one line each


def test_the_readme_scene_is_a_valid_scenario():
    import yaml

    from stages.plan.scenario import parse_scenario

    text = (ROOT / "README.md").read_text().split("## Your own scene")[1]
    sc = parse_scenario(yaml.safe_load(text.split("```yaml\n")[1].split("```")[0]), "README")
    assert sc.name == "My scene" and len(sc.circles) == 1 and len(sc.step_rectangles) == 1
