"""Targets: sample clouds [N, d] over an env's matched features; the file format, validation and the registry.

File format (`.npz`, loaded with allow_pickle=False): `samples` float [N, d]; `feature_names` str [d]; `env` str;
optional `horizon` int, `sketch` str (the editable sketch spec as JSON), and for a target drawn as strokes
`stroke_names` str [K] with `stroke_labels` int [N] (the stroke each sample came from, an index into the names).
A target any share of which lies where the env certainly cannot go (`EnvSpec.reach`) is warned of by
`reach_report`; one wholly there is refused. Scripted generators live in the top-level `targets/` folder (shipped in the wheel, see `smm_studio.data_dir`), one module each (ENV, HORIZON,
DEFAULT_N, DESCRIPTION, generate(n, rng)); a user's own generators load from a folder named by `--targets-dir` or
$SMM_STUDIO_TARGETS_DIR.
"""

from __future__ import annotations

import importlib.util
import io
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smm_studio.common import UserError, data_dir
from smm_studio.envs import get_spec
from smm_studio.files import atomic_write_bytes, npz_bytes

MIN_SAMPLES = 10
MAX_SAMPLES = 200_000
MAX_FILE_BYTES = 64 * 1024 * 1024
MIN_FRACTION_IN_BOUNDS = 0.5
# Below this a share out of reach is noise at the edge of reach, not worth a word: the paper's push targets put
# 1.0-1.5% of their tip samples at object centres a few mm past the tip's reach.
WARN_OUT_OF_REACH = 0.02


@dataclass
class Target:
    samples: np.ndarray  # [N, d] float64
    feature_names: tuple[str, ...]
    env: str
    horizon: int
    name: str = "target"
    sketch: str | None = None  # editable sketch spec (JSON), for targets drawn in the studio
    stroke_names: tuple[str, ...] | None = None  # a drawn target's strokes (see smm_studio.sketch.SketchSamples)
    stroke_labels: np.ndarray | None = None  # [N] int: each sample's stroke, an index into stroke_names

    def __post_init__(self) -> None:
        validate(self)

    def reach(self) -> ReachReport:
        """Where this target lies out of its env's reach (`reach_report`)."""
        return reach_report(self.samples, self.env, self.stroke_names, self.stroke_labels)

    def stroke_weights(self) -> np.ndarray | None:
        """Each stroke's share of the samples (its weight, as the sketch split the samples); None without labels."""
        if self.stroke_labels is None:
            return None
        return np.bincount(self.stroke_labels, minlength=len(self.stroke_names)) / len(self.stroke_labels)

    def to_bytes(self) -> bytes:
        extra = {} if self.sketch is None else {"sketch": np.array(self.sketch)}
        if self.stroke_labels is not None:
            extra |= {"stroke_names": np.array(self.stroke_names, dtype=str), "stroke_labels": self.stroke_labels}
        return npz_bytes(samples=self.samples, feature_names=np.array(self.feature_names), env=np.array(self.env),
                         horizon=np.array(self.horizon), **extra)

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temp file, then rename): a crash never leaves a half-written target behind."""
        path = Path(path)
        try:
            atomic_write_bytes(path, self.to_bytes())
        except (IsADirectoryError, NotADirectoryError, FileExistsError, PermissionError) as exc:
            # The path is the user's choice (`targets make --out`, a studio name): say why it cannot be written.
            raise UserError(f"cannot write target file {str(path)!r}: {exc.strerror}") from None
        return path


@dataclass(frozen=True)
class ReachReport:
    """Where a target lies out of its env's reach (`EnvSpec.reach`)."""

    env: str
    excess: np.ndarray  # [N] float: how far past the farthest limit each sample lies (0 within reach)
    limits: tuple[tuple[str, float], ...]  # (limit description, share of all samples beyond it), those with any
    strokes: tuple[tuple[str, float], ...]  # (stroke name, share of its own samples out of reach), those with any

    @property
    def out(self) -> np.ndarray:
        """[N] bool: the samples out of reach."""
        return self.excess > 0

    @property
    def share(self) -> float:
        return float(self.out.mean())

    def worth_a_warning(self) -> bool:
        return self.share >= WARN_OUT_OF_REACH

    def message(self) -> str:
        """E.g. "12% of the target lies out of pusher-draw's reach: 12% farther than ...; strokes: c2 (80% of it)"."""
        return f"{_percent(self.share)} of the target lies out of {self.env}'s reach: {self.details()}"

    def warning(self, radius: float) -> str:
        """`message` and what it costs a match at `radius` (`match_note`): what the CLI and the studio say."""
        return f"{self.message()}; {self.match_note(radius)}"

    def past_radius(self, radius: float) -> float:
        """The share of the target more than `radius` past a limit: no state within `radius` of it can be reached,
        so no policy matches it at that radius (closer, a reachable state can still lie within it)."""
        return float((self.excess > radius).mean())

    def match_note(self, radius: float) -> str:
        """What the share out of reach costs a match at `radius` (the run's metric radius), e.g. "all of it within
        the 0.05 match radius of the reach, where states still match it"."""
        past = self.past_radius(radius)
        if past == 0:
            return f"all of it within the {radius:g} match radius of the reach, where states still match it"
        return f"{_percent(past)} more than the {radius:g} match radius past it, which no policy can match"

    def details(self) -> str:
        """Each limit's share, then the strokes out of reach."""
        text = ", ".join(f"{_percent(share)} {description}" for description, share in self.limits)
        if self.strokes:
            text += "; strokes: " + ", ".join(f"{name} ({_percent(share)} of it)" for name, share in self.strokes)
        return text


def _percent(share: float) -> str:
    return f"{share:.0%}" if share >= 0.1 or share == 0 else f"{share:.1%}"


def reach_report(samples: np.ndarray, env: str, stroke_names: tuple[str, ...] | None = None,
                 stroke_labels: np.ndarray | None = None) -> ReachReport:
    """Which of `samples` [N, d] (env's features) lie out of the env's reach, by limit and, for labelled samples,
    by stroke."""
    excess, limits = np.zeros(len(samples)), []
    for limit in get_spec(env).reach:
        past = limit.excess(samples)
        if (past > 0).any():
            limits.append((limit.description, float((past > 0).mean())))
        excess = np.maximum(excess, past)
    out = excess > 0
    strokes = []
    if stroke_labels is not None and out.any():
        for k, name in enumerate(stroke_names):
            mine = stroke_labels == k
            if (out & mine).any():
                strokes.append((name, float(out[mine].mean())))
    return ReachReport(env, excess, tuple(limits), tuple(strokes))


def validate(target: Target) -> None:
    """Raise UserError naming the first problem with a target."""
    spec = get_spec(target.env)
    samples = target.samples
    if samples.dtype.kind not in "fiu":
        raise UserError(f"target samples must be numbers, got dtype {samples.dtype}")
    if samples.ndim != 2:
        raise UserError(f"target samples must be a 2-D array [N, d], got shape {samples.shape}")
    n, d = samples.shape
    if d != spec.feature_dim:
        raise UserError(
            f"target has {d} columns but env {spec.name!r} matches {spec.feature_dim} features "
            f"({', '.join(spec.feature_names)})"
        )
    if n < MIN_SAMPLES:
        raise UserError(f"target has {n} samples; at least {MIN_SAMPLES} are needed")
    if n > MAX_SAMPLES:
        raise UserError(f"target has {n} samples; the limit is {MAX_SAMPLES}")
    if not np.isfinite(samples).all():
        raise UserError(f"target has {int((~np.isfinite(samples)).any(axis=1).sum())} samples with NaN or inf")
    if tuple(target.feature_names) != spec.feature_names:
        raise UserError(
            f"target features {list(target.feature_names)} do not match env {spec.name!r} "
            f"features {list(spec.feature_names)}"
        )
    low, high = spec.bounds()
    inside = ((samples >= low) & (samples <= high)).all(axis=1).mean()
    if inside < MIN_FRACTION_IN_BOUNDS:
        raise UserError(
            f"only {inside:.0%} of target samples lie inside env {spec.name!r}'s reachable bounds "
            f"{list(zip(spec.feature_low, spec.feature_high))}"
        )
    if not 1 <= target.horizon <= 100_000:
        raise UserError(f"target horizon must be between 1 and 100000, got {target.horizon}")
    _validate_strokes(target, n)
    reach = reach_report(samples, spec.name)
    if reach.out.all():
        raise UserError(f"the whole target lies out of env {spec.name}'s reach ({reach.details()}); no policy can "
                        f"follow it: draw where the robot can go")
    target.samples = samples.astype(np.float64, copy=False)
    target.feature_names = tuple(target.feature_names)


def _validate_strokes(target: Target, n: int) -> None:
    names, labels = target.stroke_names, target.stroke_labels
    if (names is None) != (labels is None):
        raise UserError("a target's stroke labels and stroke names come together; it has only one of them")
    if labels is None:
        return
    names, labels = tuple(str(s) for s in names), np.asarray(labels)
    if not names:
        raise UserError("a target with stroke labels needs at least one stroke name")
    if labels.dtype.kind not in "iu" or labels.shape != (n,):
        raise UserError(f"target stroke labels must be {n} integers (one per sample), got dtype {labels.dtype} "
                        f"shape {labels.shape}")
    if labels.min() < 0 or labels.max() >= len(names):
        raise UserError(f"target stroke labels must index its {len(names)} stroke names, got values "
                        f"{labels.min()}..{labels.max()}")
    target.stroke_names, target.stroke_labels = names, labels.astype(np.int64, copy=False)


def _read_str(arrays: dict[str, np.ndarray], key: str) -> str:
    value = arrays[key]
    if value.dtype.kind != "U" or value.ndim != 0:
        raise UserError(f"target field {key!r} must be a single string, got dtype {value.dtype} shape {value.shape}")
    return str(value)


_FIELDS = ("samples", "env", "feature_names", "horizon", "sketch", "stroke_names", "stroke_labels")


def _read_member(archive: zipfile.ZipFile, member: str, key: str, name: str) -> np.ndarray:
    """One .npy member, refusing object dtypes and any size beyond the file limit before allocating it: the zip's
    declared size bounds what is decompressed (a zip bomb stops there) and the header's shape is checked against
    the bytes actually present (a 16-byte member cannot claim a 16 TiB array)."""
    info = archive.getinfo(member)
    if info.file_size > MAX_FILE_BYTES:
        raise UserError(f"array {key!r} in target file {name!r} unpacks to {info.file_size / 2**20:.0f} MiB; "
                        f"the limit is {MAX_FILE_BYTES // 2**20} MiB")
    raw = io.BytesIO(archive.read(info))
    version = np.lib.format.read_magic(raw)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(raw)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(raw)
    else:
        raise ValueError(f"unsupported .npy format version {version}")
    if dtype.hasobject:
        raise UserError(f"array {key!r} in target file {name!r} holds pickled Python objects; only numbers and "
                        f"strings are accepted")
    if math.prod(shape) * dtype.itemsize > len(raw.getbuffer()) - raw.tell():
        raise ValueError(f"array {key!r} is truncated")
    raw.seek(0)
    return np.lib.format.read_array(raw, allow_pickle=False)


def _read_arrays(data: bytes, name: str) -> dict[str, np.ndarray]:
    """The target fields present in a .npz file's bytes."""
    if data.startswith(b"\x93NUMPY"):
        raise UserError(f"target file {name!r} is a single .npy array; a .npz with a 'samples' array is needed")
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except Exception as exc:  # zipfile raises many kinds on corrupt input; any of them means "not an archive"
        raise UserError(f"target file {name!r} is not a valid .npz archive ({exc.__class__.__name__})") from None
    with archive:
        members = {m[: -len(".npy")]: m for m in archive.namelist() if m.endswith(".npy")}
        if "samples" not in members:
            raise UserError(f"target file {name!r} has no 'samples' array (found: {sorted(members)})")
        arrays = {}
        for key in _FIELDS:
            if key in members:
                try:
                    arrays[key] = _read_member(archive, members[key], key, name)
                except UserError:
                    raise
                except Exception as exc:  # corrupt zip members and .npy headers surface as many exception kinds
                    raise UserError(f"target file {name!r} has an unreadable array {key!r} "
                                    f"({exc.__class__.__name__}: {exc})") from None
    return arrays


def target_from_bytes(data: bytes, name: str = "upload", env: str | None = None) -> Target:
    """Parse a target file's bytes (never unpickling anything)."""
    if len(data) == 0:
        raise UserError(f"target file {name!r} is empty (0 bytes)")
    if len(data) > MAX_FILE_BYTES:
        raise UserError(f"target file {name!r} is {len(data) / 2**20:.1f} MiB; the limit is {MAX_FILE_BYTES // 2**20} MiB")
    arrays = _read_arrays(data, name)
    file_env = _read_str(arrays, "env") if "env" in arrays else None
    if file_env is None and env is None:
        raise UserError(f"target file {name!r} does not say which env it is for (no 'env' field)")
    if file_env is not None and env is not None and file_env != env:
        raise UserError(f"target file {name!r} is for env {file_env!r}, not {env!r}")
    env = file_env or env
    spec = get_spec(env)
    if "feature_names" in arrays:
        names = arrays["feature_names"]
        if names.dtype.kind != "U" or names.ndim != 1:
            raise UserError(f"target field 'feature_names' must be a 1-D string array in {name!r}")
        feature_names = tuple(str(s) for s in names)
    else:
        feature_names = spec.feature_names
    horizon = spec.default_horizon
    if "horizon" in arrays:
        h = arrays["horizon"]
        if h.dtype.kind not in "iu" or h.ndim != 0:
            raise UserError(f"target field 'horizon' must be one integer in {name!r}")
        horizon = int(h)
    sketch = _read_str(arrays, "sketch") if "sketch" in arrays else None
    stroke_names = arrays.get("stroke_names")
    if stroke_names is not None and (stroke_names.dtype.kind != "U" or stroke_names.ndim != 1):
        raise UserError(f"target field 'stroke_names' must be a 1-D string array in {name!r}")
    return Target(samples=arrays["samples"], feature_names=feature_names, env=env, horizon=horizon, name=name,
                  sketch=sketch, stroke_names=None if stroke_names is None else tuple(str(s) for s in stroke_names),
                  stroke_labels=arrays.get("stroke_labels"))


def load_target_file(path: str | os.PathLike, env: str | None = None) -> Target:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"target file {str(path)!r} " + ("is not a file" if path.exists() else "does not exist"))
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise UserError(f"target file {str(path)!r} is {size / 2**20:.1f} MiB; the limit is {MAX_FILE_BYTES // 2**20} MiB")
    return target_from_bytes(path.read_bytes(), name=path.stem, env=env)


# --- scripted generators ---------------------------------------------------------------------------------------

TARGETS_DIR_ENV = "SMM_STUDIO_TARGETS_DIR"
"""Environment variable naming a folder of the user's own generator modules (like `--targets-dir`)."""

_GENERATOR_FIELDS = ("ENV", "HORIZON", "DEFAULT_N", "DESCRIPTION", "generate")


def _generators_in(folder: Path) -> dict[str, Path]:
    return {p.stem.replace("_", "-"): p for p in sorted(folder.glob("*.py")) if not p.stem.startswith("_")}


def user_targets_dir(targets_dir: str | os.PathLike | None = None) -> Path | None:
    """The folder of the user's own generators: `targets_dir` if given, else $SMM_STUDIO_TARGETS_DIR, else None."""
    chosen = targets_dir if targets_dir is not None else os.environ.get(TARGETS_DIR_ENV) or None
    if chosen is None:
        return None
    folder = Path(chosen)
    if not folder.is_dir():
        source = "--targets-dir" if targets_dir is not None else f"${TARGETS_DIR_ENV}"
        raise UserError(f"{source} {str(folder)!r} is not a folder")
    return folder


def _script_modules(targets_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Name -> module file of every generator: the packaged ones, then the user's (which may not reuse a name)."""
    scripts = _generators_in(data_dir("targets"))
    folder = user_targets_dir(targets_dir)
    if folder is not None:
        for name, path in _generators_in(folder).items():
            if name in scripts:
                raise UserError(f"target generator {str(path)!r} has the name of the built-in target {name!r}; "
                                f"rename the file")
            scripts[name] = path
    return scripts


def _load_script(name: str, targets_dir: str | os.PathLike | None = None):
    scripts = _script_modules(targets_dir)
    if name not in scripts:
        raise UserError(f"unknown target {name!r}; scripted targets: {', '.join(scripts)}")
    path = scripts[name]
    spec = importlib.util.spec_from_file_location(f"smm_targets_{name.replace('-', '_')}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # a user's generator may fail in any way; name the file, not a traceback
        raise UserError(f"target generator {str(path)!r} failed to load ({exc.__class__.__name__}: {exc})") from None
    missing = [field for field in _GENERATOR_FIELDS if not hasattr(module, field)]
    if missing:
        raise UserError(f"target generator {str(path)!r} does not define {', '.join(missing)} "
                        f"(a generator module sets {', '.join(_GENERATOR_FIELDS)})")
    return module


def scripted_targets(targets_dir: str | os.PathLike | None = None) -> dict[str, dict]:
    """Name -> {env, horizon, default_n, description, path} for every generator (packaged and the user's)."""
    out = {}
    for name, path in _script_modules(targets_dir).items():
        m = _load_script(name, targets_dir)
        out[name] = {"env": m.ENV, "horizon": m.HORIZON, "default_n": m.DEFAULT_N, "description": m.DESCRIPTION,
                     "path": path}
    return out


def make_scripted(name: str, n: int | None = None, seed: int = 0,
                  targets_dir: str | os.PathLike | None = None) -> Target:
    """Run generator `name` (packaged, or in the user's targets folder) for `n` samples (default: its DEFAULT_N)."""
    module = _load_script(name, targets_dir)
    n = module.DEFAULT_N if n is None else n
    if n < MIN_SAMPLES or n > MAX_SAMPLES:
        raise UserError(f"sample count must be between {MIN_SAMPLES} and {MAX_SAMPLES}, got {n}")
    try:
        samples = np.asarray(module.generate(n, np.random.default_rng(seed)))
    except Exception as exc:  # as above: the user's code
        raise UserError(f"target generator {name!r} failed ({exc.__class__.__name__}: {exc})") from None
    spec = get_spec(module.ENV)
    return Target(samples=samples, feature_names=spec.feature_names, env=module.ENV, horizon=module.HORIZON, name=name)


def load_target(name_or_path: str, env: str | None = None, seed: int = 0,
                targets_dir: str | os.PathLike | None = None) -> Target:
    """A scripted target by name (packaged, or in the user's targets folder), or a target file by path."""
    scripts = _script_modules(targets_dir)
    if name_or_path in scripts:
        target = make_scripted(name_or_path, seed=seed, targets_dir=targets_dir)
        if env is not None and target.env != env:
            raise UserError(f"scripted target {name_or_path!r} is for env {target.env!r}, not {env!r}")
        return target
    if name_or_path.endswith(".npz") or os.sep in name_or_path or Path(name_or_path).exists():
        return load_target_file(name_or_path, env=env)
    raise UserError(
        f"target {name_or_path!r} is neither a scripted target ({', '.join(scripts)}) nor an existing .npz file"
    )
