#!/usr/bin/env python3
"""How the overlap measures of one `overlap --measure all` run differ (issue 36, item 4).

    .venv/bin/python scripts/compare_measures.py runs/gt-val [--scene DIR] [--pictures OUT]

Reads the folder's pairs.csv (NSO, the frustum overlap and each measure on request, both
directions per pair) and prints, as Markdown tables:
- the correlation (Pearson and Spearman) between the measures, over directed pairs;
- the pairs each would select for a matcher's training set by SuperGlue's rule (the mean of
  both directions in [0.4, 0.8]) and by a stricter one (both directions ≥ 0.5), and how many
  of one's selection another rejects;
- the pairs they disagree on most, and with --scene and --pictures, side-by-side pictures of
  the first of them (PNG, the two colour images and the values).
Only NumPy and Pillow: no boxoverlap import, so the numbers come from the files alone.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

ORDER = ["nso", "frustum", "reprojection", "superglue", "loftr", "mapanything", "mapanything_224", "mapanything_mvs"]


def read(folder: Path) -> tuple[list[tuple[str, str]], dict[str, np.ndarray]]:
    with open(folder / "pairs.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or []
    measures = [m for m in ORDER if f"{m}_ab" in header and f"{m}_ba" in header]
    values = {}
    for m in measures:
        ab = np.array([float(r[f"{m}_ab"]) if r[f"{m}_ab"] else np.nan for r in rows])
        ba = np.array([float(r[f"{m}_ba"]) if r[f"{m}_ba"] else np.nan for r in rows])
        values[m] = np.stack([ab, ba], axis=1)
    return [(r["name_a"], r["name_b"]) for r in rows], values


def ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks (ties share their mean rank), for Spearman's coefficient."""
    order = np.argsort(x, kind="mergesort")
    sorted_x = x[order]
    r = np.empty(len(x))
    start = 0
    while start < len(x):
        end = start
        while end + 1 < len(x) and sorted_x[end + 1] == sorted_x[start]:
            end += 1
        r[order[start:end + 1]] = 0.5 * (start + end)
        start = end + 1
    return r


def correlation(values: dict[str, np.ndarray], nonzero: bool) -> str:
    names = list(values)
    directed = {m: v.reshape(-1) for m, v in values.items()}
    keep = np.all([np.isfinite(d) for d in directed.values()], axis=0)
    if nonzero:
        keep &= np.any([d > 0 for d in directed.values()], axis=0)
    lines = [f"| {'pairs with a measure > 0' if nonzero else 'every directed pair'} ({keep.sum():,}) | "
             + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for a in names:
        cells = []
        for b in names:
            x, y = directed[a][keep], directed[b][keep]
            pearson = float(np.corrcoef(x, y)[0, 1])
            spearman = float(np.corrcoef(ranks(x), ranks(y))[0, 1])
            cells.append(f"{pearson:.3f} / {spearman:.3f}")
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


RULES = {
    "mean in [0.4, 0.8]": lambda v: (v.mean(axis=1) >= 0.4) & (v.mean(axis=1) <= 0.8),
    "both ≥ 0.5": lambda v: v.min(axis=1) >= 0.5,
}


def selections(values: dict[str, np.ndarray]) -> str:
    out = []
    names = [m for m in values if m != "frustum"] + (["frustum"] if "frustum" in values else [])
    for rule, select in RULES.items():
        chosen = {m: select(np.nan_to_num(v, nan=-1.0)) for m, v in values.items()}
        out.append(f"\n**{rule}** — pairs selected, and the share of the row's selection the column rejects:\n")
        out.append("| measure | selected | " + " | ".join(f"rejected by {m}" for m in names) + " |")
        out.append("|---" * (len(names) + 2) + "|")
        for a in names:
            cells = []
            for b in names:
                both = chosen[a].sum()
                rejected = (chosen[a] & ~chosen[b]).sum()
                cells.append("—" if a == b else f"{rejected / max(both, 1):.1%}")
            out.append(f"| {a} | {chosen[a].sum():,} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def disagreements(pairs: list[tuple[str, str]], values: dict[str, np.ndarray], a: str, b: str,
                  count: int) -> list[int]:
    """Pairs that SuperGlue's rule selects by one measure and not the other, largest gap in the
    mean of both directions first."""
    select = RULES["mean in [0.4, 0.8]"]
    va, vb = np.nan_to_num(values[a], nan=-1.0), np.nan_to_num(values[b], nan=-1.0)
    differ = np.flatnonzero(select(va) != select(vb))
    gap = np.abs(va.mean(axis=1) - vb.mean(axis=1))[differ]
    return [int(i) for i in differ[np.argsort(-gap)][:count]]


def picture(scene: Path, pair: tuple[str, str], text: str, out: Path) -> None:
    from PIL import Image, ImageDraw

    def colour(name: str) -> Image.Image:
        for suffix in (".color.png", ".color.jpg"):
            for folder in (scene, scene / "data"):
                p = folder / f"{name}{suffix}"
                if p.exists():
                    return Image.open(p).convert("RGB").resize((320, 240))
        raise FileNotFoundError(f"{scene}: no colour image of {name}")

    a, b = colour(pair[0]), colour(pair[1])
    canvas = Image.new("RGB", (640, 240 + 40), "white")
    canvas.paste(a, (0, 0))
    canvas.paste(b, (320, 0))
    ImageDraw.Draw(canvas).text((6, 246), text, fill="black")
    canvas.save(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="an `overlap --measure all` output folder")
    parser.add_argument("--scene", type=Path, help="the scene, for pictures of disagreeing pairs")
    parser.add_argument("--pictures", type=Path, help="folder for the pictures (with --scene)")
    parser.add_argument("--examples", type=int, default=3, help="disagreeing pairs listed per comparison")
    args = parser.parse_args()
    pairs, values = read(args.folder)
    print(f"## {args.folder} — {len(pairs):,} pairs, measures {', '.join(values)}\n")
    print(correlation(values, nonzero=False) + "\n")
    print(correlation(values, nonzero=True))
    print(selections(values))
    names = list(values)
    comparisons = [("nso", m) for m in names if m not in ("nso", "frustum")]
    if {"reprojection", "superglue"} <= set(names):
        comparisons.append(("reprojection", "superglue"))
    for a, b in comparisons:
        picked = disagreements(pairs, values, a, b, args.examples)
        print(f"\nSuperGlue's rule by {a} against {b}: pairs selected by one only, largest gap first\n")
        print(f"| pair | {a} a→b / b→a | {b} a→b / b→a |\n|---|---|---|")
        for k in picked:
            print(f"| {pairs[k][0]} – {pairs[k][1]} | {values[a][k, 0]:.3f} / {values[a][k, 1]:.3f} "
                  f"| {values[b][k, 0]:.3f} / {values[b][k, 1]:.3f} |")
        if args.scene and args.pictures and picked:
            args.pictures.mkdir(parents=True, exist_ok=True)
            k = picked[0]
            text = (f"{pairs[k][0]} | {pairs[k][1]}   {a} {values[a][k, 0]:.2f}/{values[a][k, 1]:.2f}   "
                    f"{b} {values[b][k, 0]:.2f}/{values[b][k, 1]:.2f}")
            picture(args.scene, pairs[k], text, args.pictures / f"{args.folder.name}-{a}-vs-{b}.png")


if __name__ == "__main__":
    main()
