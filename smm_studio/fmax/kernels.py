"""The C++ kernels (sac_kernels.cpp: SAC's update, the discriminator's tanh), compiled on first use and cached; SAC
and the discriminator run their torch code without them.

The build needs a C++ compiler and ninja (a pip dependency) and takes ~10-40 s once per machine, source and torch
version (`scripts/install.sh` does it); the cache is $XDG_CACHE_HOME/smm-studio/kernels (default ~/.cache/...).
SMM_STUDIO_KERNELS=0 turns them off.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("sac_kernels.cpp")
# -fno-trapping-math: without it GCC keeps the loops with selects (fast_tanh) scalar, in case a branch not taken
# would trap. torch itself is built with it.
FLAGS = ["-O3", "-march=native", "-fopenmp-simd", "-fno-trapping-math"]


@functools.cache
def kernels_available() -> bool:
    """Whether torch.ops.smm_sac is loaded (building it first if needed); False, with one warning, if it cannot be."""
    if os.environ.get("SMM_STUDIO_KERNELS", "1") == "0":
        return False
    # -march=native: the name carries the CPU's flags so a shared cache never runs another CPU's build.
    key = SOURCE.read_bytes() + torch.__version__.encode() + " ".join(FLAGS).encode() + _cpu_id().encode()
    name = f"smm_sac_{hashlib.sha256(key).hexdigest()[:12]}"
    build_dir = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "smm-studio" / "kernels" / name
    library = build_dir / f"{name}.so"
    if library.exists():
        try:  # ~20 ms, where torch's load() would spend ~1 s importing its build tools to find it up to date
            torch.ops.load_library(str(library))
            return True
        except OSError:  # a build cut short: rebuild below
            pass
    try:
        from torch.utils.cpp_extension import load

        build_dir.mkdir(parents=True, exist_ok=True)
        load(name=name, sources=[str(SOURCE)], extra_cflags=FLAGS, build_directory=str(build_dir),
             is_python_module=False, verbose=False)
    except Exception as exc:  # no compiler, no ninja, a failed build: the torch path is the same algorithm
        message = str(exc).strip().splitlines()
        print(f"warning: C++ kernels unavailable, using the slower torch path ({exc.__class__.__name__}"
              f"{': ' + message[-1] if message else ''})", file=sys.stderr)
        return False
    return True


def _cpu_id() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next((line for line in f if line.startswith("flags")), platform.processor())
    except OSError:
        return platform.processor() + platform.machine()
