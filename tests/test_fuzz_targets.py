"""Fuzzing target_from_bytes: whatever the bytes, it returns a valid Target or raises UserError, nothing else."""

import io
import string

import hypothesis.extra.numpy as hnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smm_studio import UserError
from smm_studio.envs import ENV_NAMES, get_spec
from smm_studio.targets import MAX_SAMPLES, MIN_SAMPLES, Target, target_from_bytes

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ENVS = st.sampled_from([*ENV_NAMES, "mars-rover"])
SAVEZ_ARGS = {"file", "args", "allow_pickle", "kwds"}  # np.savez's own parameters cannot be array names


def check(data: bytes, env: str | None) -> None:
    try:
        target = target_from_bytes(data, name="fuzz", env=env)
    except UserError as exc:
        assert str(exc) and "\n" not in str(exc)  # one line for the CLI and the studio alike
        return
    assert isinstance(target, Target)
    spec = get_spec(target.env)
    assert env is None or target.env == env
    assert target.samples.dtype == np.float64 and np.isfinite(target.samples).all()
    assert MIN_SAMPLES <= len(target.samples) <= MAX_SAMPLES
    assert target.samples.shape[1] == spec.feature_dim and target.feature_names == spec.feature_names
    assert 1 <= target.horizon <= 100_000


def npz(arrays: dict, compressed: bool) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


any_dtype = st.one_of(hnp.scalar_dtypes(), hnp.unicode_string_dtypes(max_len=8), hnp.byte_string_dtypes(max_len=8))
any_array = hnp.arrays(any_dtype, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=12))


@st.composite
def plausible_samples(draw):
    """Near-valid samples for some env: the right column count often, values mostly in bounds, a few NaN/inf/huge."""
    spec = get_spec(draw(st.sampled_from(ENV_NAMES)))
    d = draw(st.sampled_from([spec.feature_dim, spec.feature_dim, 1, 3]))
    n = draw(st.integers(0, 40))
    low, high = (np.resize(b, d) for b in spec.bounds())
    values = draw(hnp.arrays(np.float64, (n, d), elements=st.floats(0, 1)))
    samples = (low + values * (high - low)).astype(draw(st.sampled_from([np.float64, np.float32, np.int64])))
    if n and samples.dtype.kind == "f" and draw(st.booleans()):
        samples[draw(st.integers(0, n - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e30]))
    return samples


def field(name: str):
    """A field's usual form or anything at all."""
    usual = {
        "samples": plausible_samples(),
        "env": ENVS.map(np.array),
        "feature_names": st.sampled_from(ENV_NAMES).map(lambda e: np.array(get_spec(e).feature_names)),
        "horizon": st.integers(-5, 200_000).map(np.array),
        "sketch": st.text(max_size=50).map(np.array),
    }[name]
    return st.one_of(usual, usual, any_array)


@st.composite
def archives(draw) -> dict:
    arrays = {name: draw(field(name)) for name in ("samples", "env", "feature_names", "horizon", "sketch")
              if draw(st.integers(0, 4))}  # each field present four times in five
    keys = st.text(string.ascii_letters + "_", min_size=1, max_size=8).filter(lambda k: k not in SAVEZ_ARGS)
    extra = draw(st.dictionaries(keys, any_array, max_size=2))
    return {**extra, **arrays}


@FUZZ
@given(st.binary(max_size=4096), st.none() | ENVS)
def test_arbitrary_bytes(data, env):
    check(data, env)


@FUZZ
@given(archives(), st.booleans(), st.none() | ENVS)
def test_arbitrary_archives(arrays, compressed, env):
    check(npz(arrays, compressed), env)


@FUZZ
@given(archives(), st.booleans(), st.data())
def test_damaged_archives(arrays, compressed, data):
    """Bit flips, overwritten runs, truncation and appended junk in a real archive: zip and .npy parsing paths."""
    raw = bytearray(npz(arrays, compressed))
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(raw) - 1))
        action = data.draw(st.sampled_from(["flip", "overwrite", "truncate", "append"]))
        if action == "flip":
            raw[at] ^= 1 << data.draw(st.integers(0, 7))
        elif action == "overwrite":
            junk = data.draw(st.binary(min_size=1, max_size=16))
            raw[at:at + len(junk)] = junk
        elif action == "truncate":
            del raw[at:]
        else:
            raw += data.draw(st.binary(min_size=1, max_size=64))
        if not raw:
            break
    check(bytes(raw), None)


def test_the_fuzzers_reach_valid_targets():
    """Not vacuous: a well-formed archive of the generated kind parses."""
    spec = get_spec("point-mass")
    low, high = spec.bounds()
    samples = np.random.default_rng(0).uniform(low, high, size=(40, 2))
    target = target_from_bytes(npz({"samples": samples, "env": np.array("point-mass")}, compressed=True))
    np.testing.assert_array_equal(target.samples, samples)
