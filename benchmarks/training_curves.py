"""A curves record under docs/results/ from run folders: each run's training evaluations (metrics.jsonl) against
minutes or env steps, which the docs draw as a figure (`{{ curves: results/NAME.json }}`,
docs/hooks/results_tables.py).

    python benchmarks/training_curves.py RUN_DIR [RUN_DIR ...] --out docs/results/NAME.json --title TITLE
        --command COMMAND [--labels L ...] [--metrics push_success precision] [--x minutes|env_steps]
        [--mark 30 "30 minutes"] [--commit C] [--machine M]

COMMAND is how the runs were trained (the record's provenance; the runs do not record it). Minutes are the
trainer's clock (`wall_s`), which a resumed run continues. The record is replaced atomically.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import commit, machine  # noqa: E402  (a script beside this one)

from smm_studio.runs.store import Run  # noqa: E402

AXES = {"minutes": "minutes of training", "env_steps": "env steps"}
METRIC_LABELS = {"push_success": "push success", "precision": "precision", "recall": "recall",
                 "mass_tv": "mass TV", "block_in_box": "block in the box", "box_cells_visited": "box cells visited"}


def run_points(run_dir: Path, metrics: list[str]) -> dict[str, list[float]]:
    rows = Run(run_dir).metrics()
    if not rows:
        raise ValueError(f"{run_dir}: no evaluations in metrics.jsonl")
    missing = [m for m in metrics if m not in rows[-1]]
    if missing:
        raise ValueError(f"{run_dir}: its evaluations have no {', '.join(missing)}")
    points = {"minutes": [round(r["wall_s"] / 60, 3) for r in rows], "env_steps": [r["env_steps"] for r in rows]}
    return points | {m: [round(float(r[m]), 4) for r in rows] for m in metrics}


def dumps(record: dict) -> str:
    """The record as indented JSON with each curve's lists of points on one line each (a diff per run, not per
    number)."""
    lists = {}
    tag = uuid.uuid4().hex  # in each placeholder, so no title or label can be mistaken for one

    def placeholder(values: list) -> str:
        key = f"@{tag}-{len(lists)}@"
        lists[key] = json.dumps(values)
        return key

    shown = {**record, "curves": [{**c, "points": {k: placeholder(v) for k, v in c["points"].items()}}
                                  for c in record["curves"]]}
    text = json.dumps(shown, indent=1)
    for key, values in lists.items():
        text = text.replace(f'"{key}"', values)
    return text


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", required=True, type=Path, help="the record, docs/results/NAME.json for the docs")
    parser.add_argument("--title", required=True)
    parser.add_argument("--command", required=True, help="how the runs were trained")
    parser.add_argument("--labels", nargs="+", help="one per run (default: the run folders' names)")
    parser.add_argument("--metrics", nargs="+", default=["precision", "recall"])
    parser.add_argument("--x", choices=tuple(AXES), default="minutes")
    parser.add_argument("--mark", nargs=2, action="append", default=[], metavar=("X", "LABEL"))
    parser.add_argument("--commit", default=None, help="the runs' code (default: this checkout's)")
    parser.add_argument("--machine", default=None, help="where the runs trained (default: this machine)")
    args = parser.parse_args(argv)
    labels = args.labels or [p.name for p in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"{len(labels)} labels for {len(args.runs)} runs")
    provenance = {"command": args.command, "date": datetime.date.today().isoformat(),
                  "commit": args.commit or commit(), "machine": args.machine or machine()}
    try:
        marks = [[float(x), label] for x, label in args.mark]
    except ValueError:
        parser.error(f"--mark X LABEL: X must be a number on the x axis, got {[x for x, _ in args.mark]}")
    try:
        curves = [{"label": label, **provenance, "points": run_points(run, args.metrics)}
                  for run, label in zip(args.runs, labels)]
    except ValueError as exc:
        parser.error(str(exc))
    record = {"title": args.title, "x": args.x, "x_label": AXES[args.x],
              "metrics": [[m, METRIC_LABELS.get(m, m)] for m in args.metrics], "marks": marks, "curves": curves}
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(dumps(record) + "\n")
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
