"""scripts/seed_table.py against `boxoverlap eval`'s own rows over seeds: three tiny runs,
evaluated together in one call and one call each, give the same mean ± sd.

Run: `.venv/bin/python -m pytest tests/python -q -k seed_table` after `cargo build --release`
(target/release/boxoverlap, or BOXOVERLAP_BIN).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("BOXOVERLAP_BIN", REPO / "target" / "release" / "boxoverlap")).absolute()
SCRIPT = REPO / "scripts" / "seed_table.py"
RECORD = REPO / "docs" / "experiments" / "recipe-default" / "eval-tum-box-s2.json"

spec = importlib.util.spec_from_file_location("seed_table", SCRIPT)
assert spec is not None and spec.loader is not None
seed_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(seed_table)


def run_cli(*args: str) -> str:
    result = subprocess.run([str(BINARY), *args], capture_output=True, text=True)
    assert result.returncode == 0, f"boxoverlap {' '.join(args)}:\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def evals(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """Three seeds of a tiny box model on a synthetic room: one eval of all three (its own rows
    over seeds) and one eval each."""
    root = tmp_path_factory.mktemp("seeds")
    scene, gt = root / "scene", root / "gt"
    run_cli("synth", "--out", str(scene), "--frames", "8", "--width", "64", "--height", "48",
            "--supersampling", "1", "--seed", "3")
    run_cli("overlap", str(scene), "--points", "500", "--out", str(gt))
    checkpoints = []
    for seed in range(3):
        run = root / f"box-s{seed}"
        run_cli("train", str(scene), "--train-gt", str(gt), "--val-gt", str(gt), "--out", str(run),
                "--steps", str(2 + seed), "--input", "32x48", "--batch", "6", "--group", "3", "--dim", "8",
                "--backbone", "small", "--seed", str(seed))
        checkpoints.append(run / "last")
    common = [str(scene), "--gt", str(gt), "--train-gt", str(gt), "--scale", "--pairs", "28"]
    together = root / "together.json"
    models = [a for c in checkpoints for a in ("--model", f"box={c}")]
    run_cli("eval", *common, *models, "--json", str(together))
    singles = []
    for i, c in enumerate(checkpoints):
        single = root / f"single-{i}.json"
        run_cli("eval", *common, "--model", f"box={c}", "--json", str(single))
        singles.append(single)
    return together, singles


def test_separate_evals_give_evals_own_rows_over_seeds(evals: tuple[Path, list[Path]]) -> None:
    together, singles = evals
    [own] = json.loads(together.read_text())["seeds"]
    runs = seed_table.runs_of(singles)
    assert list(runs) == ["box"] and len(runs["box"]) == 3
    assert [r["steps"] for r in runs["box"]] == own["steps"] == [2, 3, 4]
    compared = 0
    for _, field, _ in seed_table.COLUMNS:
        got = seed_table.spread([r[field] for r in runs["box"] if r[field] is not None])
        if own.get(field) is None:
            assert got is None, field
            continue
        assert got is not None, field
        assert got[0] == pytest.approx(own[field]["mean"], abs=1e-12), field
        assert got[1] == pytest.approx(own[field]["sd"], abs=1e-12), field
        compared += 1
    assert compared >= 5  # L1, RMSE, Acc<0.1, relations and scale at the least
    table = subprocess.run([sys.executable, str(SCRIPT), *map(str, singles)], capture_output=True, text=True,
                           check=True).stdout
    # Header, separator, the three runs, their mean ± sd.
    assert len(table.splitlines()) == 6 and "| **box, mean ± sd of 3** | 2, 3, 4 |" in table


def test_the_recorded_run_reads_as_its_confusion_counts() -> None:
    # The TUM box run of docs/experiments/recipe-default.md: 157 of 276 true zoom-ins and 69 of
    # 125 zoom-outs recalled (its confusion's counts, zoom-in first), one run: sd 0.
    [run] = seed_table.runs_of([RECORD])["box"]
    counts = json.loads(RECORD.read_text())["rows"][0]["relations"]["counts"]
    assert run["zoom_in_recall"] == pytest.approx(counts[0][0] / sum(counts[0])) == pytest.approx(157 / 276)
    assert run["zoom_out_recall"] == pytest.approx(counts[1][1] / sum(counts[1])) == pytest.approx(69 / 125)
    assert run["steps"] == 3000
    assert seed_table.spread([run["acc_01"]]) == (run["acc_01"], 0.0)
    assert seed_table.spread([0.1, 0.3]) == pytest.approx((0.2, 0.1414213562373095))


def test_runs_that_cannot_be_pooled_are_refused(evals: tuple[Path, list[Path]], tmp_path: Path) -> None:
    together, singles = evals
    with pytest.raises(seed_table.Refused, match="holds 3 runs"):
        seed_table.runs_of([together])
    other = json.loads(singles[0].read_text())
    other["pairs"] = 10
    moved = tmp_path / "other-pairs.json"
    moved.write_text(json.dumps(other))
    with pytest.raises(seed_table.Refused, match="the same pairs"):
        seed_table.runs_of([singles[1], moved])
    # Same pairs, other ground truth: refused by content hash (records without one pass).
    other = json.loads(singles[0].read_text())
    assert len(other["gt_hash"]) == 16
    other["gt_hash"] = "0" * 16
    moved.write_text(json.dumps(other))
    with pytest.raises(seed_table.Refused, match="the same ground truth"):
        seed_table.runs_of([singles[1], moved])
    del other["gt_hash"]
    moved.write_text(json.dumps(other))
    assert len(seed_table.runs_of([singles[1], moved])["box"]) == 2
    del other["seeds"]
    moved.write_text(json.dumps(other))
    with pytest.raises(seed_table.Refused, match="NAME=CHECKPOINT"):
        seed_table.runs_of([moved])
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    result = subprocess.run([sys.executable, str(SCRIPT), str(broken)], capture_output=True, text=True)
    assert result.returncode == 1 and "broken.json: not an `eval --json` file" in result.stderr
