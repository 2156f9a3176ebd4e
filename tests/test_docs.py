"""The documentation: the site builds with `mkdocs build --strict`, the commands it shows are real, the README stays
short and its status table is the one the result records give.

The blocks of Getting started marked `<!-- tested by tests/test_docs.py -->` run as written, with `STEPS` set to a
few thousand env steps; every `smm-studio ...` line in a shell block of the README or the site parses with the CLI's
own parser.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smm_studio import REPO_ROOT
from smm_studio.cli import build_parser

DOCS = REPO_ROOT / "docs"
README = REPO_ROOT / "README.md"
TESTED = "<!-- tested by tests/test_docs.py"
FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```", re.M | re.S)
STEPS = "2000"  # env steps for the Getting-started runs: enough to train, evaluate and save, in seconds


def pages() -> list[Path]:
    return [README, *sorted(p for p in DOCS.rglob("*.md") if "hooks" not in p.parts)]


def blocks(text: str, language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(text) if lang == language]


def marked_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of each fenced block right after a `tested by` marker."""
    out = []
    for marker in re.finditer(re.escape(TESTED) + r"[^\n]*-->\n", text):
        match = FENCE.match(text, marker.end())
        assert match, f"a {TESTED} marker is not followed by a fenced block"
        out.append((match.group(1), match.group(2)))
    return out


def shell_commands(text: str) -> list[list[str]]:
    """Every `smm-studio ...` command of the page's bash blocks, split as a shell would ($STEPS expanded)."""
    commands = []
    for body in blocks(text, "bash"):
        for line in body.replace("\\\n", " ").splitlines():
            words = shlex.split(line.replace("$STEPS", STEPS), comments=True)
            if words and words[0] == "smm-studio":
                commands.append(words[1:])
    return commands


def test_readme_is_short_and_keeps_the_setup_commands():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    assert "bash scripts/serve.sh" in text and "bash scripts/test.sh" in text
    assert "mkdocs serve" in text


def results_hook():
    """docs/hooks/results_tables.py, the hook that renders the result records (docs/hooks is not a package)."""
    sys.path.insert(0, str(DOCS / "hooks"))
    try:
        import results_tables
    finally:
        sys.path.pop(0)
    return results_tables


def test_readme_status_table_is_the_records():
    results_tables = results_hook()
    text = README.read_text()
    assert results_tables.readme_with_status(text) == text, (
        "README.md's status table is stale: run `python docs/hooks/results_tables.py --readme`")


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(REPO_ROOT)))
def test_every_shown_command_parses(page):
    parser = build_parser()
    for argv in shell_commands(page.read_text()):
        try:
            parser.parse_args(argv)
        except SystemExit as exc:
            pytest.fail(f"{page.name}: `smm-studio {shlex.join(argv)}` does not parse (exit {exc.code})")


@pytest.mark.slow
def test_getting_started_runs_as_written(tmp_path):
    tested = marked_blocks((DOCS / "getting-started.md").read_text())
    assert [lang for lang, _ in tested] == ["bash", "python"]
    env = {**os.environ, "STEPS": STEPS, "PYTHONPATH": os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])}
    # `smm-studio` as the package under test, not whatever is on PATH.
    cli = f'smm-studio() {{ {shlex.quote(sys.executable)} -m smm_studio "$@"; }}\n'
    for lang, body in tested:
        argv = ["bash", "-euo", "pipefail", "-c", cli + body] if lang == "bash" else [sys.executable, "-c", body]
        proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"{lang} block failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        if lang == "bash":
            assert "precision" in proc.stdout and (tmp_path / "runs/first/eval/metrics.json").is_file()
        else:
            assert re.search(r"precision \d\.\d{3}, recall \d\.\d{3}", proc.stdout), proc.stdout
    assert (tmp_path / "runs/from-python/config.json").is_file()


def test_the_generator_on_the_targets_page_makes_a_target(tmp_path):
    from smm_studio.targets import load_target

    (tested,) = marked_blocks((DOCS / "targets.md").read_text())
    assert tested[0] == "python"
    (tmp_path / "my_ring.py").write_text(tested[1])
    target = load_target("my-ring", targets_dir=tmp_path)
    assert target.env == "point-mass" and target.samples.shape == (4000, 2)
    radius = np.linalg.norm(target.samples, axis=1)
    assert abs(np.median(radius) - 10.0) < 0.2


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None,
                    reason="needs the docs extra (scripts/install.sh installs it)")
@pytest.mark.slow
def test_site_builds_strict(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "PYTHONPATH": os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    site = tmp_path / "site"
    cli = (site / "cli" / "index.html").read_text()
    for command in ("smm-studio train", "smm-studio eval", "smm-studio sweep", "--env-steps"):
        assert command in cli  # the reference is generated from the parser
    status = (site / "index.html").read_text()
    assert "{{" not in status and "fetch-push" in status  # the status table was rendered from the records
    assert (site / "reward-shapes.png").stat().st_size > 10_000
    for record in results_hook().curves_records():  # each curves record's figure, drawn into the build
        assert (site / record.relative_to(DOCS).with_suffix(".png")).stat().st_size > 10_000
    assert "object_x" in (site / "environments" / "index.html").read_text()  # the env table from the EnvSpecs


def test_a_curves_record_from_run_folders_renders_as_a_figure_with_its_provenance(tmp_path):
    """benchmarks/training_curves.py keeps each run's evaluations; the docs hook draws them and lists where they come
    from."""
    results_tables = results_hook()

    for seed, success in ((0, [0.0, 0.5, 0.9]), (1, [0.1, 0.2, 0.3])):
        run = tmp_path / f"run-{seed}"
        run.mkdir()
        rows = [{"env_steps": 1000 * (i + 1), "wall_s": 60.0 * (i + 1), "push_success": s, "precision": 0.9}
                for i, s in enumerate(success)]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "results").mkdir()
    out = tmp_path / "results" / "curves-demo.json"
    proc = subprocess.run([sys.executable, str(REPO_ROOT / "benchmarks" / "training_curves.py"),
                           str(tmp_path / "run-0"), str(tmp_path / "run-1"), "--out", str(out), "--title", "Demo",
                           "--command", "smm-studio train --seed S", "--labels", "seed 0", "@0@",
                           "--metrics", "push_success", "precision", "--mark", "2", "the budget"],
                          capture_output=True, text=True, cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    record = results_tables.load(out)
    assert [c["points"]["push_success"] for c in record["curves"]] == [[0.0, 0.5, 0.9], [0.1, 0.2, 0.3]]
    assert record["curves"][1]["points"]["minutes"] == [1.0, 2.0, 3.0]
    assert record["curves"][1]["label"] == "@0@"  # text that looks like the writer's own list placeholders
    assert results_tables.curves_png(record)[:8] == b"\x89PNG\r\n\x1a\n"
    text = results_tables.expand("{{ curves: results/curves-demo.json }}", "results/page.md", docs=tmp_path)
    assert "![Demo](curves-demo.png)" in text
    assert "- all curves: `smm-studio train --seed S`" in text
    assert results_tables.curves_records(tmp_path) == [out]
    bad = subprocess.run([sys.executable, str(REPO_ROOT / "benchmarks" / "training_curves.py"),
                          str(tmp_path / "run-0"), "--out", str(tmp_path / "x.json"), "--title", "t", "--command", "c",
                          "--metrics", "recall"], capture_output=True, text=True, cwd=REPO_ROOT)
    assert bad.returncode == 2 and "no recall" in bad.stderr
    bad_mark = subprocess.run([sys.executable, str(REPO_ROOT / "benchmarks" / "training_curves.py"),
                               str(tmp_path / "run-0"), "--out", str(tmp_path / "y.json"), "--title", "t", "--command",
                               "c", "--mark", "half", "the budget"], capture_output=True, text=True, cwd=REPO_ROOT)
    assert bad_mark.returncode == 2 and "--mark X LABEL: X must be a number" in bad_mark.stderr
    assert not (tmp_path / "y.json").exists()
