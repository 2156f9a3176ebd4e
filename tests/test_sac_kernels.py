"""The C++ SAC update (smm_studio/fmax/sac_kernels.cpp) against the hand-written torch one and the autograd
reference, the discriminator's tanh against torch's, and the fallback when they cannot be built. The torch update is checked against the reference in float64 in
tests/test_sac.py."""

import copy
import os

import pytest
import torch
import torch.utils.cpp_extension

from smm_studio.fmax import discriminator, kernels
from smm_studio.fmax.discriminator import Discriminator, DiscriminatorTrainer
from smm_studio.fmax.sac import SAC
from smm_studio.fmax.sac_fast import FastSAC
from test_sac import assert_same_sac_state  # tests/ is on sys.path under pytest

if os.environ.get("SMM_STUDIO_KERNELS") == "0":
    pytest.skip("C++ kernels turned off (SMM_STUDIO_KERNELS=0)", allow_module_level=True)


def test_kernels_build_and_load():
    # Not a skip: where a compiler is available (CI installs one) a broken build must fail loudly here.
    assert kernels.kernels_available()
    assert FastSAC(3, 2, (8,), 1e-3, 0.99, 0.01, 0.1, False, -2.0).use_kernels


def test_residual_tanh_adds_tanh_within_float32_rounding():
    assert kernels.kernels_available()
    h = torch.cat([torch.linspace(-30, 30, 200_001), torch.tensor([0.0, -0.0, 1e-30, -1e-8, 0.0625, -0.0625,
                                                                   float("inf"), float("-inf")])])
    tanh = torch.zeros(len(h))
    torch.ops.smm_sac.residual_tanh_(tanh, h)
    assert (tanh.double() - torch.tanh(h.double())).abs().max() < 2.5e-7  # torch's float32 tanh: 3e-8
    assert tanh[-6] == h[-6] and tanh[-5] == h[-5]  # 1e-30, -1e-8: near 0 the odd series keeps tanh x = x, not 1 - 1 = 0
    x = torch.randn(len(h))
    got = x.clone()
    torch.ops.smm_sac.residual_tanh_(got, h)
    torch.testing.assert_close(got, x + torch.tanh(h), rtol=0, atol=6e-7)


def test_residual_tanh_refuses_what_it_cannot_read():
    assert kernels.kernels_available()
    with pytest.raises(RuntimeError, match="contiguous float32"):
        torch.ops.smm_sac.residual_tanh_(torch.zeros(4, dtype=torch.float64), torch.zeros(4, dtype=torch.float64))
    with pytest.raises(RuntimeError, match="contiguous float32"):
        torch.ops.smm_sac.residual_tanh_(torch.zeros(4, 3), torch.zeros(3, 4).t())
    with pytest.raises(RuntimeError, match="same shape"):
        torch.ops.smm_sac.residual_tanh_(torch.zeros(4), torch.zeros(5))


def test_reward_logits_with_the_kernel_tanh_equal_the_torch_ones(monkeypatch):
    torch.manual_seed(0)
    disc = Discriminator(torch.tensor([1.0, -2.0]), torch.tensor([3.0, 0.5]), hidden=32, blocks=3)
    trainer = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=1.0)
    for _ in range(20):
        trainer.update(torch.randn(128, 2) * 3 + 1, torch.randn(128, 2))
    features = torch.randn(3000, 2) * 4
    assert kernels.kernels_available()
    with_kernel = disc.logits_eval(features)
    monkeypatch.setattr(discriminator, "kernels_available", lambda: False)
    torch.testing.assert_close(with_kernel, disc.logits_eval(features), rtol=0, atol=2e-6)


def test_kernel_tanh_gradients_equal_torch_tanh_ones_to_second_order():
    assert kernels.kernels_available()
    x = (torch.randn(64, 3) * 3).requires_grad_(True)

    def first_and_second(tanh):
        (grad,) = torch.autograd.grad(tanh(x).pow(3).sum(), x, create_graph=True)
        return grad, torch.autograd.grad(grad.pow(2).sum(), x)[0]

    for got, expected in zip(first_and_second(torch.ops.smm_sac.tanh), first_and_second(torch.tanh)):
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_a_discriminator_update_with_the_kernel_tanh_equals_the_torch_one(monkeypatch):
    # BCE and the gradient penalty's double backward through the kernel: the same losses and gradients from the same
    # state, up to float32 rounding (the two tanh differ by <= 2.5e-7)
    torch.manual_seed(0)
    disc = Discriminator(torch.tensor([1.0, -2.0]), torch.tensor([3.0, 0.5]), hidden=32, blocks=3)
    warmup = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=1.0)
    for _ in range(20):  # away from the initial weights
        warmup.update(torch.randn(128, 2) * 3 + 1, torch.randn(128, 2))
    target, policy = torch.randn(128, 2) * 3 + 1, torch.randn(128, 2)

    def update(use_kernel):
        monkeypatch.setattr(discriminator, "kernels_available", lambda: use_kernel)
        copy_ = copy.deepcopy(disc)
        stats = DiscriminatorTrainer(copy_, lr=1e-3, grad_pen_weight=1.0, grad_pen_batch=64, seed=1).update(target, policy)
        return stats, {name: p.grad for name, p in copy_.named_parameters()}

    assert kernels.kernels_available()
    (stats, grads), (torch_stats, torch_grads) = update(True), update(False)
    assert torch_stats["grad_pen"] > 0
    for key in ("disc_loss", "grad_pen"):
        torch.testing.assert_close(stats[key], torch_stats[key], rtol=1e-5, atol=1e-6)
    for name, grad in torch_grads.items():
        torch.testing.assert_close(grads[name], grad, rtol=1e-4, atol=1e-6)


def minibatch(generator, n, obs_dim, act_dim, per_row_discount=False):
    """obs, action, reward, next_obs and, with per_row_discount, an n-step batch's discount per row."""
    batch = (torch.randn(n, obs_dim, generator=generator), torch.rand(n, act_dim, generator=generator) * 2 - 1,
             torch.randn(n, generator=generator), torch.randn(n, obs_dim, generator=generator))
    return batch + (0.99 ** torch.randint(1, 6, (n,), generator=generator).float(),) if per_row_discount else batch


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


@pytest.mark.parametrize("per_row_discount", [False, True])
@pytest.mark.parametrize("auto_temperature", [False, True])
def test_kernel_update_equals_the_autograd_reference_in_float32(auto_temperature, per_row_discount):
    torch.manual_seed(0)
    fast = FastSAC(3, 2, (64, 64, 64, 64), 1e-3, 0.99, 0.05, 0.2, auto_temperature, -2.0)
    assert fast.use_kernels
    reference = SAC(3, 2, (64, 64, 64, 64), 1e-3, 0.99, 0.05, 0.2, auto_temperature, -2.0)
    reference.load_state_dict(fast.state_dict())
    data = torch.Generator().manual_seed(1)
    for step in range(6):
        batch = minibatch(data, 256, 3, 2, per_row_discount)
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
    assert "C++ kernels unavailable" in err and "g++: command not found" in err


def test_a_cached_build_loads_without_building(monkeypatch):
    def must_not_build(*args, **kwargs):
        raise AssertionError("rebuilt a cached build")

    assert kernels.kernels_available()  # built (or found) once
    monkeypatch.setattr(torch.utils.cpp_extension, "load", must_not_build)
    assert kernels.kernels_available.__wrapped__() is True
