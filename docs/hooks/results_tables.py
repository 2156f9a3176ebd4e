"""Tables of measured figures, rendered from the result records under docs/results/ (an mkdocs hook).

A page writes `{{ table: results/NAME.json }}` for one record's table, `{{ curves: results/NAME.json }}` for a
curves record's figure (NAME.png, drawn into the build from the record) or `{{ status }}` for the one-row-per-task
status table; the numbers come from the records, each with its command, date, commit and machine listed under the
table, so no figure in the docs is typed twice. A record is transcribed (`rows`: one dict per row, `columns`:
[key, header] pairs), a benchmark's own `--json` output kept by `benchmarks/record.py` (`benchmark`, `result`),
which RENDERERS turns into rows, or a pointer to a sweep's own results.csv (`csv`, kept under docs/sweeps/). A
curves record (`curves`: one per run, each a label, its provenance and its evaluations' `points`, a list per
`x` and per metric; `metrics`: [key, axis label] pairs; `marks`: [x, label] pairs) is what
benchmarks/training_curves.py writes from run folders.
`python docs/hooks/results_tables.py --readme` writes the status table into README.md between its markers;
tests/test_docs.py checks that the README's copy is current.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent
README = DOCS.parent / "README.md"
# Not after a backtick: a placeholder in inline code is shown, not expanded (the pages that explain them).
PLACEHOLDER = re.compile(r"(?<!`)\{\{\s*(table|status|curves)\s*(?::\s*([^}\s]+))?\s*\}\}")
STATUS_TASKS = ("point-mass", "pusher-draw", "pusher-push", "fetch-push")
STATUS_COLUMNS = (("task", "task"), ("divergence", "divergence"), ("budget", "budget"), ("figure", "measured"),
                  ("date", "date"), ("command", "reproduce"))
PROVENANCE = ("command", "date", "commit", "machine", "source")
README_BEGIN, README_END = "<!-- status table: docs/hooks/results_tables.py --readme -->", "<!-- end status table -->"


class RecordError(ValueError):
    pass


def load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RecordError(f"{path}: {exc}") from None


def _cell(value) -> str:
    if value is None:
        return ""
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(columns, rows) -> str:
    lines = ["| " + " | ".join(header for _, header in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(key)) for key, _ in columns) + " |" for row in rows]
    return "\n".join(lines)


def _sac_throughput(result: dict) -> tuple[list, list]:
    """benchmarks/sac_throughput.py --json: one row per network setting (64x4, 256x2)."""
    settings = sorted(key.removeprefix("ours_update_") for key in result if key.startswith("ours_update_"))
    if not settings:
        raise RecordError("sac_throughput: no ours_update_* figures")
    rows = []
    for name in settings:
        ours, sb3 = result[f"ours_{name}"], result.get(f"sb3_{name}")
        rows.append({
            "setting": name, "ours": ours, "torch": result.get(f"ours_torch_{name}"),
            "trainer": result[f"ours_trainer_{name}"], "sb3": sb3 if sb3 is not None else "not installed",
            "ratio": f"**{ours / sb3:.2f}x**" if sb3 else "",
            "bound": f"{result[f'flop_fraction_{name}']:.0%} of {result[f'flop_bound_{name}']}/s "
                     f"at {result[f'matmul_gflops_{name}']} GFLOP/s",
            # records before 2026-12-23 have no bound of the whole phase
            "phase": (f"{result[f'phase_flop_fraction_{name}']:.0%} of {result[f'phase_flop_bound_{name}']}/s"
                      if f"phase_flop_fraction_{name}" in result else "not measured"),
            # only where wide layers ran in bfloat16 (and records from 2026-12-24 on)
            "mixed": (f"{result[f'mixed_flop_fraction_{name}']:.0%} of {result[f'mixed_flop_bound_{name}']}/s "
                      f"(bfloat16 at {result[f'matmul_bf16_gflops_{name}']} GFLOP/s); the phase "
                      f"{result[f'mixed_phase_flop_fraction_{name}']:.0%}"
                      if f"mixed_flop_fraction_{name}" in result else "-"),
        })
    columns = [("setting", "network"), ("ours", "ours: SAC updates/s"), ("torch", "torch-call update"),
               ("trainer", "with the reward pass"), ("sb3", "stable-baselines3"), ("ratio", "ours / sb3"),
               ("bound", "`SAC.update` vs the float32 FLOP bound"),
               ("phase", "with the reward pass vs the phase's bound"),
               ("mixed", "`SAC.update` vs the bound with its bfloat16 layers at bfloat16's rate")]
    return columns, rows


def _user_drawings(result: dict) -> tuple[list, list]:
    """benchmarks/user_drawings.py --json: one row per drawing, seed and setting."""
    rows = []
    for run in result["runs"]:
        e = run["eval"]
        first = "never" if run["match_first_s"] is None else \
            f"{run['match_first_s']:.0f} s ({run['match_first_env_steps'] / 1000:.0f}k)"
        shares = e.get("stroke_shares") or {}
        gap = max((abs(shares[n] - w) for n, w in (e.get("stroke_weights") or {}).items()), default=None) \
            if len(shares) > 1 else None
        rows.append({
            "drawing": run["drawing"], "kind": run["kind"], "env": run["env"],
            "setting": ", ".join(f"{k}={v}" for k, v in run.get("settings", {}).items()) or "preset",
            "budget": f"seed {run['seed']}, {run['budget']}", "first": first,
            "end": f"{'**' if run['matched_at_end'] else ''}{e['precision']:.2f} / {e['recall']:.2f}"
                   f"{'**' if run['matched_at_end'] else ''}",
            "tv": f"{e['mass_tv']:.2f} ({e['mass_tv_floor']:.2f})", "gap": "-" if gap is None else f"{gap:.2f}",
        })
    columns = [("drawing", "drawing"), ("kind", "kind"), ("env", "env"), ("setting", "setting"),
               ("budget", "seed, budget"), ("first", "first training evaluation at the goal"),
               ("end", "last policy: precision / recall (bold: at the goal)"), ("tv", "mass TV (floor)"),
               ("gap", "worst stroke-share gap")]
    return columns, rows


def _iteration_profile(result: dict) -> tuple[list, list]:
    """benchmarks/iteration_profile.py --json: one row per env and variant, where the time goes."""
    rows = []
    for run in result["runs"]:
        groups, shares = run["groups"], run["shares"]
        variant = ", ".join(f"{k}={v}" for k, v in run["settings"].items()) or "preset"
        rows.append({
            # "label": a record comparing code, not settings, names each run's code
            "env": run["env"], "variant": run.get("label", variant),
            "thread": "own thread" if run["parallel_discriminator"] else "training thread",
            "wall": f"**{run['wall_ms_per_1k_steps']:.0f}**", "cpu": f"{run['cpu_ms_per_1k_steps']:.0f}",
            "rate": f"{run['env_steps_per_wall_s']:.0f}",
            "groups": ", ".join(f"{g} {groups[g]:.0%}" for g in ("discriminator", "sac", "collect", "evaluate")),
            "parts": f"disc update {shares['disc_update']:.0%}, reward pass {shares['reward_pass']:.0%}, "
                     f"SAC update {shares['sac_update']:.0%}, env step {shares['env_step']:.0%}",
        })
    columns = [("env", "env"), ("variant", "variant"), ("thread", "discriminator on"),
               ("wall", "wall ms per 1000 env steps"), ("cpu", "CPU ms per 1000"), ("rate", "env steps/s"),
               ("groups", "share of the CPU"), ("parts", "of which")]
    return columns, rows


def _disc_update(result: dict) -> tuple[list, list]:
    """benchmarks/disc_update.py --json: one row per env and preset's update, one per env's reward pass."""
    rows = []
    for key, rate in result.items():
        if key.startswith("updates_per_s_"):
            env, preset = key.removeprefix("updates_per_s_").rsplit("_", 1)
            rows.append({"what": f"{env}, `{preset}` preset: an update", "rate": f"{rate:.1f} updates/s",
                         "bound": f"**{result[f'flop_fraction_{env}_{preset}']:.0%}** of "
                                  f"{result[f'flop_bound_{env}_{preset}']:.0f}/s at "
                                  f"{result[f'matmul_gflops_{env}_{preset}']:.0f} GFLOP/s"})
        elif key.startswith("reward_rows_per_s_") and not key.startswith("reward_rows_per_s_plain_"):
            env = key.removeprefix("reward_rows_per_s_")
            rows.append({"what": f"{env}: the reward pass (`logits_eval`)",
                         "rate": f"{rate:,.0f} rows/s ({result[f'reward_rows_per_s_plain_{env}']:,.0f} "
                                 "by an eval-mode forward)",
                         "bound": f"**{result[f'reward_flop_fraction_{env}']:.0%}**"})
    columns = [("what", "what"), ("rate", "rate"), ("bound", "of the float32 FLOP bound")]
    return columns, rows


def _scripted_push(result: dict) -> tuple[list, list]:
    """benchmarks/scripted_push.py --json: one row for every start, one per start region."""
    rows = [{"starts": "every start", "episodes": result["episodes"], "success": f"**{result['push_success']:.0%}**"}]
    for name, region in result["by_start"].items():
        share = region["push_success"]
        rows.append({"starts": f"object at {name} from the goal", "episodes": region["episodes"],
                     "success": "-" if share is None else f"{share:.0%}"})
    columns = [("starts", "object starts"), ("episodes", "episodes"),
               ("success", "scripted pushes ending within 0.1 m of the goal")]
    return columns, rows


RENDERERS = {"sac_throughput": _sac_throughput, "user_drawings": _user_drawings,
             "iteration_profile": _iteration_profile, "disc_update": _disc_update, "scripted_push": _scripted_push}


def _sweep_csv(path: Path) -> tuple[list, list]:
    """A sweep's results.csv (smm_studio.sweeps.results), in the order it is written: best first."""
    rows = []
    with path.open(newline="") as f:
        for trial in csv.DictReader(f):
            rows.append({
                "trial": trial["trial"], "env_steps": f"{int(trial['env_steps']):,}",
                "final": f"{float(trial['final_precision']):.2f} / {float(trial['final_recall']):.2f}",
                "best": f"{float(trial['best_score']):.2f} ({int(trial['best_env_steps']):,})",
            })
    columns = [("trial", "trial"), ("env_steps", "env steps"), ("final", "final precision / recall"),
               ("best", "best min(P, R) (at env steps)")]
    return columns, rows


def table_rows(record: dict, docs: Path = DOCS) -> tuple[list, list]:
    if "rows" in record:
        return [tuple(c) for c in record["columns"]], record["rows"]
    if "csv" in record:
        return _sweep_csv(docs / record["csv"])
    benchmark = record.get("benchmark")
    if benchmark not in RENDERERS:
        raise RecordError(f"no rows and no renderer for benchmark {benchmark!r}")
    return RENDERERS[benchmark](record["result"])


def sources(record: dict, rows: list, unit: str = "row") -> str:
    """One line per distinct provenance: which rows (curves), the command, date, commit, machine and where it comes
    from."""
    groups: dict[tuple, list[int]] = {}
    for i, row in enumerate(rows, 1):
        key = tuple(row.get(k, record.get(k)) for k in PROVENANCE)
        groups.setdefault(key, []).append(i)
    lines = []
    for (command, date, commit, machine, source), numbers in groups.items():
        which = f"all {unit}s" if len(groups) == 1 else f"{unit} " + ", ".join(map(str, numbers))
        parts = [f"`{command}`" if command else None, date, f"commit {commit}" if commit else "commit not recorded",
                 machine, source]
        lines.append(f"- {which}: " + "; ".join(p for p in parts if p))
    return "\n".join(lines)


def render_table(path: Path, link: str, docs: Path = DOCS) -> str:
    record = load(path)
    try:
        columns, rows = table_rows(record, docs)
    except (KeyError, TypeError, ValueError, OSError) as exc:
        raise RecordError(f"{path}: malformed record ({exc})") from None
    out = [markdown_table(columns, rows), ""]
    if record.get("title"):
        out.append(record["title"] + ".")
        out.append("")
    out.append(f"Where each row comes from ([{path.name}]({link})):")
    out.append("")
    out.append(sources(record, rows))
    return "\n".join(out)


def curves_png(record: dict) -> bytes:
    """A curves record's figure: one panel per metric against `x`, one line per run (its evaluations thin, their
    running mean over a twentieth of the axis bold), each mark a dashed vertical line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    metrics, x_key = record["metrics"], record["x"]
    fig, axes = plt.subplots(len(metrics), 1, figsize=(8.0, 2.4 * len(metrics)), dpi=100, sharex=True,
                             squeeze=False)
    span = max(max(c["points"][x_key]) for c in record["curves"])
    for ax, (key, label) in zip(axes[:, 0], metrics):
        for i, curve in enumerate(record["curves"]):
            x, y = np.asarray(curve["points"][x_key], float), np.asarray(curve["points"][key], float)
            window = np.abs(x[:, None] - x[None, :]) <= span / 40  # a twentieth of the axis, centred
            ax.plot(x, y, color=f"C{i}", linewidth=0.6, alpha=0.4)
            ax.plot(x, (window * y).sum(1) / window.sum(1), color=f"C{i}", linewidth=1.8, label=curve["label"])
        for at, text in record.get("marks", []):
            ax.axvline(at, color="0.4", linestyle="--", linewidth=0.9)
            if ax is axes[0, 0]:
                ax.text(at, 1.0, " " + text, transform=ax.get_xaxis_transform(), fontsize=8, va="top", color="0.3")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, frameon=False, loc="lower right")
    axes[-1, 0].set_xlabel(record["x_label"])
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png")
    plt.close(fig)
    return out.getvalue()


def curves_records(docs: Path = DOCS) -> list[Path]:
    """Every curves record under docs/results/."""
    return [p for p in sorted((docs / "results").glob("*.json")) if "curves" in load(p)]


def render_curves(path: Path, link: str) -> str:
    record = load(path)
    try:
        curves = record["curves"]
        figure = f"![{record['title']}]({Path(link).with_suffix('.png').as_posix()})"
        where = f"Where each curve comes from ([{path.name}]({link})):"
        return "\n".join([figure, "", record["title"] + ".", "", where, "", sources(record, curves, "curve")])
    except (KeyError, TypeError) as exc:
        raise RecordError(f"{path}: malformed curves record ({exc})") from None


def status_rows(docs: Path = DOCS) -> list[dict]:
    rows = []
    for task in STATUS_TASKS:
        record = load(docs / "results" / f"{task}.json")
        marked = [r for r in record["rows"] if r.get("status")]
        if len(marked) != 1:
            raise RecordError(f"results/{task}.json: expected one row with \"status\": true, found {len(marked)}")
        row = {k: marked[0].get(k, record.get(k)) for k in ("divergence", "budget", "figure", "date", "command")}
        row["command"] = f"`{row['command']}`"
        rows.append({"task": task, **row})
    return rows


def render_status(docs_link: str, docs: Path = DOCS) -> str:
    """The status table, each task linked to its results page under docs_link ("docs/" from the README)."""
    rows = status_rows(docs)
    for row in rows:
        row["task"] = f"[{row['task']}]({docs_link}results/{row['task']}.md)"
    return markdown_table(STATUS_COLUMNS, rows)


def readme_with_status(text: str, docs: Path = DOCS) -> str:
    start, end = text.find(README_BEGIN), text.find(README_END)
    if start < 0 or end < start:
        raise RecordError(f"README.md lacks the markers {README_BEGIN!r} ... {README_END!r}")
    return text[:start + len(README_BEGIN)] + "\n" + render_status("docs/", docs) + "\n" + text[end:]


def expand(markdown: str, page_path: str, docs: Path = DOCS) -> str:
    page_dir = str(Path(page_path).parent) if Path(page_path).parent != Path(".") else ""

    def replace(match: re.Match) -> str:
        kind, arg = match.group(1), match.group(2)
        if kind == "status":
            return render_status("../" * len(Path(page_dir).parts) if page_dir else "", docs)
        if not arg:
            raise RecordError(f"{page_path}: {{{{ {kind} }}}} needs a file, e.g. {{{{ {kind}: results/x.json }}}}")
        link = os.path.relpath(arg, page_dir or ".")
        return render_curves(docs / arg, link) if kind == "curves" else render_table(docs / arg, link, docs)

    return PLACEHOLDER.sub(replace, markdown)


def on_files(files, config):  # mkdocs hook: each curves record's figure beside it
    from mkdocs.exceptions import PluginError
    from mkdocs.structure.files import File

    docs = Path(config["docs_dir"])
    for path in curves_records(docs):
        try:
            png = curves_png(load(path))
        except (KeyError, TypeError, ValueError) as exc:
            raise PluginError(f"{path}: malformed curves record ({exc!r})") from None
        files.append(File.generated(config, path.with_suffix(".png").relative_to(docs).as_posix(), content=png))
    return files


def on_page_markdown(markdown, page, config, files):  # mkdocs hook
    from mkdocs.exceptions import PluginError

    try:
        return expand(markdown, page.file.src_uri, Path(config["docs_dir"]))
    except RecordError as exc:
        raise PluginError(str(exc)) from None


if __name__ == "__main__":
    if sys.argv[1:] != ["--readme"]:
        sys.exit("usage: python docs/hooks/results_tables.py --readme   (rewrite README.md's status table)")
    new = readme_with_status(README.read_text())
    tmp = README.with_suffix(".md.tmp")
    tmp.write_text(new)
    tmp.replace(README)
    print("README.md: status table rewritten from docs/results/")
