"""The trainer's SAC: `sac.SAC`'s update computed by hand-written forward and backward passes, or one C++ call.

`FastSAC.update` writes its passes out by hand (no autograd graph) and calls the fused Adam kernel directly: at
the small widths of these tasks an autograd SAC step is ~2k ATen calls, most of them bookkeeping, while the explicit
passes below are ~150, and the op count is what makes it fast (benchmarks/sac_throughput.py). Where a C++ compiler
is available the same update runs as one C++ call (sac_kernels.cpp, built by kernels.py; 1.35-1.7x faster again);
the torch passes here are what it is tested against and the fallback. The result is the reference update's
(tests/test_sac.py and tests/test_sac_kernels.py check all three).

Mixed precision: with `wide_dtype=torch.bfloat16` the hidden-to-hidden matmuls of layers at least `WIDE` units wide
run in bfloat16 (2-5x faster where the CPU multiplies bfloat16 natively: AMX tiles, AVX512-BF16); weights,
gradients, optimiser state, first and last layers and all elementwise arithmetic stay float32, so Q-values and
log-probs keep full precision.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import torch

from smm_studio.fmax.adam import adam_step, make_adam_state
from smm_studio.fmax.kernels import kernels_available
from smm_studio.fmax.sac import LOG_STD_MAX, LOG_STD_MIN, SAC, tanh_gaussian_log_prob

WIDE = 128  # narrower bfloat16 matmuls are no faster than float32 here (benchmarks/sac_throughput.py)


def wide_dtype(matmul_precision: str) -> torch.dtype | None:
    """The dtype of wide hidden matmuls for a `TrainConfig.matmul_precision`; None: the parameters' own dtype.

    "auto" is bfloat16 where this CPU multiplies it at least `BFLOAT16_MIN_SPEEDUP` times faster than float32 at
    width `WIDE`, measured (`bfloat16_speedup`): natively (AMX tiles, AVX512-BF16) it is 2-4x, emulated it is slower.
    """
    if matmul_precision == "bfloat16" or (matmul_precision == "auto" and bfloat16_speedup() >= BFLOAT16_MIN_SPEEDUP):
        return torch.bfloat16
    return None


BFLOAT16_MIN_SPEEDUP = 1.3  # the updates also cast and run float32 layers: a smaller matmul gain is no gain


@functools.cache
def bfloat16_speedup(width: int = WIDE, batch: int = 256) -> float:
    """float32's time over bfloat16's for a [batch, width] x [width, width] matmul on this CPU at the current thread
    count: the best of a few timed tries of each (~10 ms in all, once a process), so a busy core slows both."""
    def best_time(dtype: torch.dtype) -> float:
        generator = torch.Generator().manual_seed(0)
        x = torch.randn(batch, width, generator=generator).to(dtype)
        w = torch.randn(width, width, generator=generator).to(dtype)
        out = torch.empty(batch, width, dtype=dtype)
        torch.mm(x, w, out=out)  # the first call may pick and pack a kernel
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(10):
                torch.mm(x, w, out=out)
            times.append(time.perf_counter() - start)
        return min(times)

    return best_time(torch.float32) / best_time(torch.bfloat16)


_relu_backward = torch.ops.aten.threshold_backward  # grad where the ReLU's output > 0, else 0 (one call)


class _Sample(NamedTuple):
    """What the actor's half of an update needs from the policy pass on obs (made in the critic's half)."""
    acts: list[torch.Tensor]  # every policy layer's input, compute dtype
    action: torch.Tensor
    std: torch.Tensor
    noise: torch.Tensor
    in_range: torch.Tensor  # where the raw log-std is inside [LOG_STD_MIN, LOG_STD_MAX] (else no gradient)
    log_prob: torch.Tensor


class FastSAC(SAC):
    """`SAC` whose `update` is the C++ call (`use_kernels`) or the hand-written torch passes; same parameters,
    optimiser state and checkpoints."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], lr: float, gamma: float, tau: float,
                 temperature: float, auto_temperature: bool, target_entropy: float,
                 wide_dtype: torch.dtype | None = None):
        super().__init__(obs_dim, act_dim, hidden, lr, gamma, tau, temperature, auto_temperature, target_entropy)
        for optim in self.optimizers().values():
            make_adam_state(optim)
        self._policy_params = list(self.policy.parameters())
        self._q_params = list(self.q.parameters())
        self._target_params = list(self.q_target.parameters())
        self._adam_args = None  # (the optimisers' state dicts, the kernel's arguments from them)
        linears = self.policy._trunk_linears + [self.policy.head]
        self._policy_w, self._policy_b = [lin.weight for lin in linears], [lin.bias for lin in linears]
        self._q_w, self._q_b = list(self.q.weights), list(self.q.biases)
        self._target_w, self._target_b = list(self.q_target.weights), list(self.q_target.biases)
        if wide_dtype not in (None, torch.bfloat16):
            raise ValueError(f"wide_dtype must be None or torch.bfloat16, got {wide_dtype}")
        # Per layer: the dtype its matmuls run in (hidden-to-hidden layers at least WIDE wide, when asked).
        sizes = [obs_dim, *hidden]
        self._layer_dtypes = [
            wide_dtype if wide_dtype is not None and 0 < i < len(hidden) and min(sizes[i], sizes[i + 1]) >= WIDE
            else None for i in range(len(hidden) + 1)]
        self._wide = [int(d is not None) for d in self._layer_dtypes]
        # The C++ update (the same passes, float32 only); False runs the torch passes below.
        self.use_kernels = all(p.dtype == torch.float32 for p in self.parameters()) and kernels_available()

    # -- explicit forward passes that keep what their backward passes need ----------------------------------------
    def _compute_weights(self, weights, biases) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Each layer's (weight, bias) in the dtype its matmul runs in."""
        return [(w, b) if d is None else (w.to(d), b.to(d))
                for w, b, d in zip(weights, biases, self._layer_dtypes)]

    def _policy_forward(self, obs: torch.Tensor, layers) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Every layer's input in its compute dtype (obs first) and the head's output."""
        acts = []
        x = obs
        for i, (w, b) in enumerate(layers):
            if x.dtype != w.dtype:
                x = x.to(w.dtype)
            acts.append(x)
            x = torch.addmm(b, x, w.t())
            if i < len(layers) - 1:
                x = x.relu_()
        return acts, x

    @staticmethod
    def _q_forward(x: torch.Tensor, layers) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Twin-Q inputs of every layer ([num_q, batch, width], compute dtype) and the Q-values [num_q, batch, 1]."""
        acts = []
        x = x.expand(layers[0][0].shape[0], -1, -1)
        for i, (w, b) in enumerate(layers):
            if x.dtype != w.dtype:
                x = x.to(w.dtype)
            acts.append(x)
            x = torch.baddbmm(b, x, w)
            if i < len(layers) - 1:
                x = x.relu_()
        return acts, x

    def _policy_grads(self, acts: list[torch.Tensor], grad_out: torch.Tensor, layers) -> list[torch.Tensor]:
        """Backpropagate d loss / d head output through the policy MLP: gradients in parameter order."""
        grads = []
        g, dtype = grad_out, grad_out.dtype  # the parameters' dtype
        for i in range(len(layers) - 1, -1, -1):
            w, x = layers[i][0], acts[i]
            if g.dtype != w.dtype:
                g = g.to(w.dtype)
            grads += [g.sum(0, dtype=dtype), g.t().mm(x).to(dtype)]
            if i > 0:
                g = _relu_backward(g.mm(w), x, 0)
        return grads[::-1]

    @staticmethod
    def _q_grads(acts: list[torch.Tensor], grad_out: torch.Tensor, layers) -> list[torch.Tensor]:
        """Backpropagate d loss / d Q-values through both critics: gradients of weights, then biases, per layer."""
        weight_grads, bias_grads = [], []
        g, dtype = grad_out, grad_out.dtype  # the parameters' dtype
        for i in range(len(layers) - 1, -1, -1):
            w, x = layers[i][0], acts[i]
            if g.dtype != w.dtype:
                g = g.to(w.dtype)
            weight_grads.append(torch.bmm(x.transpose(1, 2), g).to(dtype))
            bias_grads.append(g.sum(1, keepdim=True, dtype=dtype))
            if i > 0:
                g = _relu_backward(torch.bmm(g, w.transpose(1, 2)), x, 0)
        return weight_grads[::-1] + bias_grads[::-1]

    @property
    def bfloat16_layers(self) -> int:
        """How many layers of each network multiply in bfloat16."""
        return sum(self._wide)

    # -- the update ------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def update(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
               discount: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One SAC step on a minibatch; returns detached losses (no host sync). `discount` as `SAC.update`'s."""
        noise = torch.randn(2 * len(obs), self.act_dim)  # next_obs rows first, as the reference's two draws
        if self.use_kernels:
            q_loss, policy_loss, entropy = torch.ops.smm_sac.update(
                obs, action, reward, next_obs, discount, noise, self._wide, self.gamma, self.tau, self.log_alpha,
                self.target_entropy, *self._kernel_adam_args)
            return {"q_loss": q_loss, "policy_loss": policy_loss, "entropy": entropy}
        alpha = self.log_alpha.detach().exp()
        q_loss, q_grads, sample = self._critic_torch(obs, action, reward, next_obs, discount, noise, alpha)
        adam_step(self.q_optim, q_grads)
        policy_loss, policy_grads = self._actor_torch(obs, sample, alpha)
        adam_step(self.policy_optim, policy_grads)
        mean_log_prob = sample.log_prob.mean()
        if self.alpha_optim is not None:
            adam_step(self.alpha_optim, [-(mean_log_prob + self.target_entropy)])
        torch._foreach_lerp_(self._target_params, self._q_params, self.tau)
        return {"q_loss": q_loss, "policy_loss": policy_loss, "entropy": -mean_log_prob}

    def set_learning_rate(self, lr: float) -> None:
        super().set_learning_rate(lr)
        self._adam_args = None  # the kernel's arguments hold the learning rate

    @property
    def _kernel_adam_args(self) -> list:
        """The optimisers' parameters, state and hyperparameters in the kernel's argument order, rebuilt when an
        optimiser's state dict was replaced (`load_state_dict` does, with its hyperparameters; nothing else changes
        them during a run)."""
        optims = (self.policy_optim, self.q_optim, self.alpha_optim)
        states = [None if o is None else o.state for o in optims]
        if self._adam_args is None or any(a is not b for a, b in zip(states, self._adam_args[0])):
            def group(optim):
                if optim is None:
                    return [[], [], []]
                per_param = [optim.state[p] for p in optim.param_groups[0]["params"]]
                return [[s[key] for s in per_param] for key in ("exp_avg", "exp_avg_sq", "step")]

            g = self.q_optim.param_groups[0]  # one lr, betas and eps for all three (`SAC`)
            self._adam_args = (states, [self._policy_params, *group(self.policy_optim), self._q_params,
                                        *group(self.q_optim), self._target_params, *group(self.alpha_optim),
                                        [g["lr"], *g["betas"], g["eps"]]])
        return self._adam_args[1]

    def _critic_torch(self, obs, action, reward, next_obs, discount, noise, alpha,
                      ) -> tuple[torch.Tensor, list, _Sample]:
        """The critic's loss and gradients, and the actor's sample (one policy pass serves both: the policy is
        unchanged until the actor step)."""
        n, a_dim = len(obs), self.act_dim
        policy_layers = self._compute_weights(self._policy_w, self._policy_b)
        acts, out = self._policy_forward(torch.cat([next_obs, obs]), policy_layers)
        mean, raw_log_std = out[:, :a_dim], out[:, a_dim:]
        log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        pre_tanh = torch.addcmul(mean, std, noise)
        squashed = torch.tanh(pre_tanh)
        log_prob = tanh_gaussian_log_prob(pre_tanh, noise, log_std)

        qt_layers = self._compute_weights(self._target_w, self._target_b)
        _, next_q = self._q_forward(torch.cat([next_obs, squashed[:n]], -1), qt_layers)
        soft_next = next_q.squeeze(-1).amin(0) - alpha * log_prob[:n]
        q_backup = (torch.add(reward, soft_next, alpha=self.gamma) if discount is None
                    else torch.addcmul(reward, discount, soft_next))
        q_layers = self._compute_weights(self._q_w, self._q_b)
        q_acts, q_out = self._q_forward(torch.cat([obs, action], -1), q_layers)
        diff = q_out.squeeze(-1) - q_backup
        q_loss = diff.square().sum() / n
        in_range = (raw_log_std[n:] >= LOG_STD_MIN) & (raw_log_std[n:] <= LOG_STD_MAX)
        sample = _Sample([x[n:] for x in acts], squashed[n:], std[n:], noise[n:], in_range, log_prob[n:])
        return q_loss, self._q_grads(q_acts, (diff * (2.0 / n)).unsqueeze(-1), q_layers), sample

    def _actor_torch(self, obs, sample: _Sample, alpha) -> tuple[torch.Tensor, list]:
        """The actor's loss and gradients, through the updated critic to the action only."""
        n = len(obs)
        q_layers = self._compute_weights(self._q_w, self._q_b)
        q_acts, q_out = self._q_forward(torch.cat([obs, sample.action], -1), q_layers)
        q_pi = q_out.squeeze(-1)
        min_q, argmin = q_pi.min(0)
        policy_loss = (alpha * sample.log_prob - min_q).mean()
        g = (argmin == torch.arange(self.q.num_q).unsqueeze(-1)).unsqueeze(-1).to(q_pi.dtype).mul_(-1.0 / n)
        for i in range(len(q_layers) - 1, 0, -1):
            w = q_layers[i][0]
            g = _relu_backward(torch.bmm(g.to(w.dtype), w.transpose(1, 2)), q_acts[i], 0)
        grad_action = torch.bmm(g.to(obs.dtype), self._q_w[0][:, self.obs_dim:].transpose(1, 2)).sum(0)
        a = sample.action
        grad_log_prob = alpha / n  # d loss / d log_prob, every row
        # d log_prob / d pre_tanh = 2 tanh(pre_tanh); d tanh / d pre_tanh = 1 - tanh^2.
        grad_pre = torch.addcmul(grad_action, grad_action, a.square(), value=-1.0).add_(a * (2 * grad_log_prob))
        grad_log_std = (grad_pre * sample.std * sample.noise - grad_log_prob) * sample.in_range
        policy_layers = self._compute_weights(self._policy_w, self._policy_b)
        return policy_loss, self._policy_grads(sample.acts, torch.cat([grad_pre, grad_log_std], -1), policy_layers)
