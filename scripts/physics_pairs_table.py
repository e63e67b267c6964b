"""The physics success@1 differences of pairs of methods in one `tsgrasp evaluate` report, each with a paired
bootstrap interval over the frames both were tried on (``eval.physics.paired_success_difference``).

    python scripts/physics_pairs_table.py --report reports/clean-continued/physics-pairs \\
        --pair previous-tsgrasp-4:previous-tsgrasp-1 --pair tsgrasp-4-noisy:tsgrasp-1-noisy [--notes FILE]

Writes ``README.md`` (the table, the report's AP and outcome rows, then the notes) into ``--report``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from from_inflated_table import physics_pair_lines  # scripts/ is on sys.path when run as a script

from tsgrasp.atomic import write_text_atomic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", type=Path, required=True, help="a tsgrasp evaluate output directory")
    ap.add_argument("--pair", action="append", required=True, metavar="FIRST:SECOND")
    ap.add_argument("--title", default="Physics success@1, pair by pair")
    ap.add_argument("--notes", type=Path, default=None, help="markdown appended under the table")
    args = ap.parse_args()
    methods = json.loads((args.report / "metrics.json").read_text())["methods"]
    pairs = []
    for pair in args.pair:
        a, _, b = pair.partition(":")
        for m in (a, b):
            if m not in methods:
                raise SystemExit(f"--pair {pair}: expected methods of {args.report}, got {m!r} (has {sorted(methods)})")
        pairs.append((a, b, f"{a} − {b}"))
    lines = physics_pair_lines(args.report, pairs)
    if not lines:
        raise SystemExit(f"{args.report}: no physics results recorded frame by frame for these pairs")
    lines = [f"# {args.title}", "", "`report.md` here is the `tsgrasp evaluate` run (its last lines give the command).",
             *lines, "", "| method | AP | physics success@1 | outcomes |", "|---|---|---|---|"]
    for name, m in methods.items():
        ph = m.get("physics", {})
        outcomes = ", ".join(f"{k} {v}" for k, v in ph.get("outcomes", {}).items())
        lines.append(f"| {name} | {m['ap']:.3f} | {ph.get('success@1', float('nan')):.3f} | {outcomes} |")
    if args.notes is not None:
        lines += ["", args.notes.read_text().rstrip()]
    write_text_atomic(args.report / "README.md", "\n".join(lines) + "\n")
    print(f"wrote {args.report / 'README.md'}")


if __name__ == "__main__":
    main()
