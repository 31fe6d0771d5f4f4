#!/usr/bin/env python3
"""The rows over seeds of Table 1 from separate `eval --json` runs (issue 34, item 2).

    python3 scripts/seed_table.py runs/tum2/eval-box-s0.json runs/tum2/eval-box-s1.json ...

`boxoverlap eval --model NAME=CHECKPOINT ...` prints the mean ± sample standard deviation of
each NAME's runs when every checkpoint is at hand in one call. Seeds trained on different
machines or days are evaluated one call each instead (`eval --model box=runs/box-s2/last
--json runs/eval-box-s2.json`, the same --gt, --pairs and --seed); this script reads those
files' per-run numbers (their `seeds` rows, one run per NAME and file) and prints, as a
Markdown table, each NAME's runs and their mean ± sd with every run's steps — the numbers
eval's own rows over seeds would give. Files scored on other pairs (--pairs, --seed) or on
other ground truth (their `gt_hash`, the content hash eval records) are refused. Only the
standard library.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

# (column, field of eval's seed row, a share printed in percent)
COLUMNS = [
    ("L1", "l1", False),
    ("RMSE", "rmse", False),
    ("Acc<0.1", "acc_01", True),
    ("relations", "relations", True),
    ("zoom-in recall", "zoom_in_recall", True),
    ("zoom-out recall", "zoom_out_recall", True),
    ("zoom-in precision", "zoom_in_precision", True),
    ("zoom-out precision", "zoom_out_precision", True),
    ("clear zoom-in recall", "clear_zoom_in_recall", True),
    ("clear zoom-out recall", "clear_zoom_out_recall", True),
    ("scale", "scale", False),
]


class Refused(Exception):
    pass


def spread(values: list[float]) -> tuple[float, float] | None:
    """Mean and sample standard deviation (n − 1; 0 for one run), as eval's rows over seeds."""
    if not values:
        return None
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, 0.0
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def runs_of(paths: list[Path]) -> dict[str, list[dict]]:
    """Each NAME's runs, in the order of the files: {"file", "model", "steps", field: value}."""
    runs: dict[str, list[dict]] = {}
    sample = None
    hashed = None
    for path in paths:
        try:
            report = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise Refused(f"{path}: not an `eval --json` file: {e}") from e
        if "seeds" not in report:
            raise Refused(f"{path}: no rows over seeds; evaluate with --model NAME=CHECKPOINT")
        drawn = (report.get("pairs"), report.get("seed"))
        if sample is None:
            sample = (drawn, path)
        elif drawn != sample[0]:
            raise Refused(
                f"{path}: pairs {drawn[0]}, seed {drawn[1]}, but {sample[1]} has pairs "
                f"{sample[0][0]}, seed {sample[0][1]}: the runs must be scored on the same pairs"
            )
        # The ground truth's content hash (records of older binaries have none).
        truth = report.get("gt_hash")
        if truth is not None:
            if hashed is None:
                hashed = (truth, path)
            elif truth != hashed[0]:
                raise Refused(
                    f"{path}: ground truth {truth} (gt_hash), but {hashed[1]} was scored on {hashed[0]}: "
                    "the runs must be scored on the same ground truth"
                )
        for row in report["seeds"]:
            if len(row["models"]) != 1:
                raise Refused(
                    f"{path}: {row['name']} holds {len(row['models'])} runs; give one checkpoint per "
                    "NAME and file (or all of them to one eval, which prints this table itself)"
                )
            run = {"file": str(path), "model": row["models"][0], "steps": row["steps"][0]}
            for _, field, _ in COLUMNS:
                value = row.get(field)
                run[field] = None if value is None else value["mean"]
            runs.setdefault(row["name"], []).append(run)
    return runs


def cell(value: float | tuple[float, float] | None, share: bool) -> str:
    if value is None:
        return "–"
    if isinstance(value, tuple):
        mean, sd = value
        return f"{100 * mean:.1f} ± {100 * sd:.1f}%" if share else f"{mean:.3f} ± {sd:.3f}"
    return f"{100 * value:.1f}%" if share else f"{value:.3f}"


def table(runs: dict[str, list[dict]]) -> str:
    lines = [
        "| run | steps | " + " | ".join(c for c, _, _ in COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 2) + "|",
    ]
    for name, group in runs.items():
        for run in group:
            cells = [cell(run[f], share) for _, f, share in COLUMNS]
            lines.append(f"| {name}: {run['model']} | {run['steps'] or '?'} | " + " | ".join(cells) + " |")
        cells = [
            cell(spread([r[f] for r in group if r[f] is not None]), share) for _, f, share in COLUMNS
        ]
        steps = ", ".join(str(r["steps"] or "?") for r in group)
        lines.append(f"| **{name}, mean ± sd of {len(group)}** | {steps} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path, help="`eval --json` outputs, one run per NAME each")
    args = parser.parse_args(argv)
    try:
        print(table(runs_of(args.files)))
    except Refused as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
