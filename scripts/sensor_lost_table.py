"""AP each model loses to a sensor model, from a `tsgrasp evaluate` report through that sensor and clean
reports of the same test frames whose methods may carry other names (e.g. made in earlier runs).

    python scripts/sensor_lost_table.py --noisy REPORT --clean REPORT:their-name=name,... [--clean ...]
        [--pairs first:second,...] [--out FILE.md]

Each ``--clean`` names a report directory and, after the colon, which of its methods is which method of the
``--noisy`` report (``old=new``; a bare name is the same in both). Prints (and with ``--out`` writes) the lost
shares with paired bootstrap intervals (``eval.metrics.bootstrap_ap_lost``) and the paired differences for
``--pairs``: below zero, the first loses less.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tsgrasp.atomic import write_text_atomic
from tsgrasp.eval.metrics import bootstrap_ap_lost, pooled_ap
from tsgrasp.eval.report import read_frame_counts


def parse_clean(spec: str) -> tuple[Path, dict[str, str]]:
    """``DIR:old=new,name`` → the directory and {name in the clean report: name in the noisy one}."""
    if ":" not in spec:
        raise ValueError(f"--clean: expected DIR:old=new,..., got {spec!r}")
    root, names = spec.rsplit(":", 1)
    pairs = [n.split("=", 1) if "=" in n else [n, n] for n in names.split(",") if n]
    return Path(root), {old: new for old, new in pairs}


def collect(noisy_dir: Path, clean_specs: list[str]) -> tuple[dict, dict]:
    noisy_all = read_frame_counts(noisy_dir)
    clean, noisy = {}, {}
    for spec in clean_specs:
        root, names = parse_clean(spec)
        counts = read_frame_counts(root)
        for old, new in names.items():
            if old not in counts or new not in noisy_all:
                raise ValueError(f"{old} (in {root}: {sorted(counts)}) → {new} (in {noisy_dir}: {sorted(noisy_all)})")
            clean[new], noisy[new] = counts[old], noisy_all[new]
    return clean, noisy


def table(clean: dict, noisy: dict, pairs: list[tuple[str, str]]) -> list[str]:
    lost = bootstrap_ap_lost(clean, noisy)
    lines = ["| model | AP clean | AP through the sensor | AP lost (95 %) |", "|---|---|---|---|"]
    for n in clean:
        lo, hi = lost["lost_ci95"][n]
        lines.append(f"| {n} | {pooled_ap(clean[n]):.3f} | {pooled_ap(noisy[n]):.3f} | {100 * lost['lost'][n]:.1f} % "
                     f"({100 * lo:.1f}–{100 * hi:.1f}) |")
    if pairs:
        lines += ["", "| pair | lost share, first minus second (points, paired 95 %) |", "|---|---|"]
        for a, b in pairs:
            lo, hi = lost["diff_ci95"][f"{a}-{b}"]
            point = lost["lost"][a] - lost["lost"][b]
            lines.append(f"| {a} − {b} | {100 * point:+.1f} ({100 * lo:+.1f} to {100 * hi:+.1f}) |")
    return lines


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap_.add_argument("--noisy", type=Path, required=True)
    ap_.add_argument("--clean", action="append", required=True)
    ap_.add_argument("--pairs", default="", help="first:second,... (names of the noisy report)")
    ap_.add_argument("--out", type=Path)
    args = ap_.parse_args()
    clean, noisy = collect(args.noisy, args.clean)
    pairs = [tuple(p.split(":", 1)) for p in args.pairs.split(",") if p]
    lines = table(clean, noisy, pairs)
    print("\n".join(lines))
    if args.out:
        write_text_atomic(args.out, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
