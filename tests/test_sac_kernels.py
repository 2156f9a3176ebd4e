"""The C++ SAC update (smm_studio/fmax/sac_kernels.cpp) against the hand-written torch one and the autograd
reference, and the fallback when it cannot be built. The torch update is checked against the reference in float64 in
tests/test_sac.py."""

import copy
import os

import pytest
import torch
import torch.utils.cpp_extension

from smm_studio.fmax import kernels
from smm_studio.fmax.sac import SAC
from smm_studio.fmax.sac_fast import FastSAC
from test_sac import assert_same_sac_state  # tests/ is on sys.path under pytest

if os.environ.get("SMM_STUDIO_KERNELS") == "0":
    pytest.skip("C++ kernels turned off (SMM_STUDIO_KERNELS=0)", allow_module_level=True)


def test_kernels_build_and_load():
    # Not a skip: where a compiler is available (CI installs one) a broken build must fail loudly here.
    assert kernels.kernels_available()
    assert FastSAC(3, 2, (8,), 1e-3, 0.99, 0.01, 0.1, False, -2.0).use_kernels


def minibatch(generator, n, obs_dim, act_dim):
    return (torch.randn(n, obs_dim, generator=generator), torch.rand(n, act_dim, generator=generator) * 2 - 1,
            torch.randn(n, generator=generator), torch.randn(n, obs_dim, generator=generator))


def run_both(hidden, obs_dim, act_dim, auto_temperature, wide_dtype, steps=6, resume_at=None):
    torch.manual_seed(0)
    fast = FastSAC(obs_dim, act_dim, hidden, 1e-3, 0.99, 0.05, 0.2, auto_temperature, -float(act_dim), wide_dtype)
    slow = copy.deepcopy(fast)
    slow.use_kernels = False
    data = torch.Generator().manual_seed(1)
    for step in range(steps):
        if step == resume_at:  # a checkpoint load replaces the optimiser state tensors: the kernel must follow
            resumed = FastSAC(obs_dim, act_dim, hidden, 1e-3, 0.99, 0.05, 0.2, auto_temperature, -float(act_dim),
                              wide_dtype)
            resumed.load_state_dict(fast.state_dict())
            for name, optim in resumed.optimizers().items():
                optim.load_state_dict(fast.optimizers()[name].state_dict())
            fast = resumed
        batch = minibatch(data, 256, obs_dim, act_dim)
        torch.manual_seed(100 + step)
        got = fast.update(*batch)
        torch.manual_seed(100 + step)
        want = slow.update(*batch)
        assert set(got) == set(want)
        yield step, got, want, fast, slow


@pytest.mark.parametrize("auto_temperature", [False, True])
@pytest.mark.parametrize("hidden,obs_dim,act_dim", [((64, 64, 64, 64), 3, 2), ((32, 32), 18, 7), ((16,), 5, 3)])
def test_kernel_update_equals_torch_update_in_float32(hidden, obs_dim, act_dim, auto_temperature):
    assert kernels.kernels_available()
    for _, got, want, fast, slow in run_both(hidden, obs_dim, act_dim, auto_temperature, None, resume_at=3):
        assert fast.use_kernels and not slow.use_kernels
        for key in want:
            torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-6)
    # Float32 rounding apart, the same parameters and optimiser state.
    assert_same_sac_state(fast, slow, rtol=1e-4, atol=1e-6, moment_atol=1e-7)


@pytest.mark.parametrize("auto_temperature", [False, True])
def test_kernel_update_equals_the_autograd_reference_in_float32(auto_temperature):
    torch.manual_seed(0)
    fast = FastSAC(3, 2, (64, 64, 64, 64), 1e-3, 0.99, 0.05, 0.2, auto_temperature, -2.0)
    assert fast.use_kernels
    reference = SAC(3, 2, (64, 64, 64, 64), 1e-3, 0.99, 0.05, 0.2, auto_temperature, -2.0)
    reference.load_state_dict(fast.state_dict())
    data = torch.Generator().manual_seed(1)
    for step in range(6):
        batch = minibatch(data, 256, 3, 2)
        torch.manual_seed(100 + step)  # the same noise: both draw next_obs's rows first
        got = fast.update(*batch)
        torch.manual_seed(100 + step)
        want = reference.update(*batch)
        for key in want:
            torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-6)
    assert_same_sac_state(fast, reference, rtol=1e-4, atol=1e-6, moment_atol=1e-7)


def test_kernel_update_with_bfloat16_wide_layers_tracks_the_torch_update():
    # bfloat16 products round differently in the two (the kernel adds biases in float32), so compare loosely; a
    # wrong or missing gradient term would be off by far more.
    for _, got, want, fast, slow in run_both((256, 256), 18, 7, True, torch.bfloat16, steps=4):
        for key in want:
            torch.testing.assert_close(got[key], want[key], rtol=0.02, atol=0.02)
    for (name, a), (_, b) in zip(fast.state_dict().items(), slow.state_dict().items()):
        assert a.dtype == torch.float32
        assert ((a - b).norm() / b.norm()).item() < 1e-3, name


def test_float64_networks_run_the_torch_update():
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        sac = FastSAC(3, 2, (8,), 1e-3, 0.99, 0.01, 0.1, False, -2.0)
    finally:
        torch.set_default_dtype(previous)
    assert not sac.use_kernels


def test_turned_off_or_failed_build_falls_back_to_torch_with_one_warning(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("SMM_STUDIO_KERNELS", "0")
    assert kernels.kernels_available.__wrapped__() is False
    monkeypatch.delenv("SMM_STUDIO_KERNELS")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # an empty cache: it must build

    def no_compiler(*args, **kwargs):
        raise RuntimeError("Error building extension 'smm_sac': g++: command not found")

    monkeypatch.setattr(torch.utils.cpp_extension, "load", no_compiler)
    assert kernels.kernels_available.__wrapped__() is False
    err = capsys.readouterr().err
    assert "C++ SAC kernels unavailable" in err and "g++: command not found" in err


def test_a_cached_build_loads_without_building(monkeypatch):
    def must_not_build(*args, **kwargs):
        raise AssertionError("rebuilt a cached build")

    assert kernels.kernels_available()  # built (or found) once
    monkeypatch.setattr(torch.utils.cpp_extension, "load", must_not_build)
    assert kernels.kernels_available.__wrapped__() is True
