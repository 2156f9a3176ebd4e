"""Run a benchmark with --json and keep its figures as a result record under docs/results/, which the documentation
renders into its tables (docs/hooks/results_tables.py), with the command, date, commit and machine beside them.

    python benchmarks/record.py sac_throughput [ARGS ...]    # writes docs/results/sac_throughput.json

ARGS go to the benchmark unchanged (`--json` is added). The record is written only when the benchmark exits 0 and
its last line of output is a JSON object; the previous record is replaced atomically.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"


def machine() -> str:
    """CPU model, logical cores, the vector units that decide matmul speed (AVX-512, native bfloat16) and the load at
    the start: runs on shared machines are only comparable with this."""
    fields = cpuinfo()
    model = fields.get("model name") or platform.processor() or platform.machine()
    names = {"avx2": "AVX2", "avx512f": "AVX-512", "avx512_bf16": "AVX512-BF16", "amx_tile": "AMX"}
    flags = fields.get("flags", "").split()
    units = [label for flag, label in names.items() if flag in flags]
    units_text = f" ({', '.join(units)})" if units else ""
    load = f", load average {os.getloadavg()[0]:.1f} at the start" if hasattr(os, "getloadavg") else ""
    return f"{model}, {os.cpu_count()} logical cores{units_text}{load}; Python {platform.python_version()}"


def cpuinfo() -> dict[str, str]:
    """The first CPU's fields of /proc/cpuinfo ({} where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return out + (" (with uncommitted changes)" if dirty else "")


def main(argv: list[str]) -> int:
    if not argv or argv[0].startswith("-"):
        sys.exit(__doc__.strip().splitlines()[2].strip())
    name, args = argv[0].removesuffix(".py"), argv[1:]
    script = ROOT / "benchmarks" / f"{name}.py"
    if not script.is_file():
        sys.exit(f"no benchmark {script}")
    command = " ".join(["python", f"benchmarks/{name}.py", *args, "--json"])
    started = datetime.datetime.now(datetime.timezone.utc)
    record = {"benchmark": name, "command": command, "date": started.strftime("%Y-%m-%d %H:%M UTC"),
              "commit": commit(), "machine": machine()}
    proc = subprocess.run([sys.executable, str(script), *args, "--json"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    sys.stdout.write(proc.stdout)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        sys.exit(f"{name} failed (exit {proc.returncode}); no record written")
    try:
        record["result"] = json.loads(lines[-1])
    except json.JSONDecodeError:
        sys.exit(f"{name}: its last line is not JSON; no record written")
    path = RESULTS / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(path)
    print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
