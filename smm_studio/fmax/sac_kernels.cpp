// FastSAC.update (smm_studio/fmax/sac_fast.py) as one C++ call: the same passes as _critic_torch and _actor_torch
// and the same fused Adam steps, with the elementwise work between matmuls in plain loops and the matmuls issued
// without biases (a broadcast bias costs baddbmm a copy). At the small widths of these tasks an update spends as long
// in per-operation overhead as in arithmetic; one call removes the Python side of ~150 operations and the loops remove
// ~80 of them. Built on first use by smm_studio/fmax/kernels.py; tests/test_sac_kernels.py checks it against the torch
// passes and the autograd reference (sac.py). The discriminator's tanh is here too (fast_tanh, below).
#include <ATen/ATen.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

using at::Tensor;
using at::TensorList;

constexpr float kLogStdMin = -20.0f, kLogStdMax = 2.0f;

bool is_float(const Tensor& t) { return t.scalar_type() == at::kFloat; }

Tensor in_dtype(const Tensor& t, at::ScalarType dtype) { return t.scalar_type() == dtype ? t : t.to(dtype); }

// y[g, r, :] = relu?(y[g, r, :] + bias[g, :]) for y [groups, rows, width] (or [rows, width]) and float32 bias.
void add_bias_relu_(Tensor& y, const Tensor& bias, bool relu) {
  const int64_t width = y.size(-1), rows = y.size(-2), groups = y.dim() == 3 ? y.size(0) : 1;
  float* out = y.data_ptr<float>();
  const Tensor bc = bias.contiguous();
  const float* b = bc.data_ptr<float>();
  for (int64_t g = 0; g < groups; ++g) {
    const float* __restrict__ bg = b + g * width;
    for (int64_t r = 0; r < rows; ++r) {
      float* __restrict__ row = out + (g * rows + r) * width;
      if (relu) {
        for (int64_t j = 0; j < width; ++j) row[j] = std::max(row[j] + bg[j], 0.0f);
      } else {
        for (int64_t j = 0; j < width; ++j) row[j] += bg[j];
      }
    }
  }
}

// g *= (x > 0): the ReLU's backward, where x is the ReLU's output (the next layer's input), both float32
// [groups, rows, width] or [rows, width]. With `sums`, also returns the masked g's sums over rows (the layer's bias
// gradient), [groups, 1, width] or [width], from the same pass.
Tensor relu_backward_(Tensor& g, const Tensor& x, bool sums) {
  const int64_t width = g.size(-1), rows = g.size(-2), groups = g.dim() == 3 ? g.size(0) : 1;
  float* gp = g.data_ptr<float>();
  const Tensor xc = x.contiguous();
  const float* xp = xc.data_ptr<float>();
  if (!sums) {
    const int64_t n = g.numel();
    for (int64_t i = 0; i < n; ++i) gp[i] = xp[i] > 0.0f ? gp[i] : 0.0f;
    return Tensor();
  }
  Tensor out = g.dim() == 3 ? at::zeros({groups, 1, width}) : at::zeros({width});
  float* sp = out.data_ptr<float>();
  for (int64_t k = 0; k < groups; ++k) {
    float* __restrict__ sum = sp + k * width;  // restrict: distinct buffers, so the loop vectorises
    for (int64_t r = 0; r < rows; ++r) {
      float* __restrict__ row = gp + (k * rows + r) * width;
      const float* __restrict__ xr = xp + (k * rows + r) * width;
      for (int64_t j = 0; j < width; ++j) {
        const float v = xr[j] > 0.0f ? row[j] : 0.0f;
        row[j] = v;
        sum[j] += v;
      }
    }
  }
  return out;
}

// The critics' scalar heads (width -> 1) as dot-product loops: a matmul with one output column costs ~15 us a call
// here, the loop ~2. x [num_q, rows, width] float32 contiguous, w [num_q, width, 1], b [num_q, 1, 1].
bool scalar_head(const Tensor& x, const Tensor& w) {
  return w.size(2) == 1 && is_float(x) && is_float(w) && x.is_contiguous();
}

Tensor head_forward(const Tensor& x, const Tensor& w, const Tensor& b) {
  const int64_t num_q = x.size(0), rows = x.size(1), width = x.size(2);
  Tensor out = at::empty({num_q, rows, 1});
  const Tensor wc = w.contiguous(), bc = b.contiguous();
  const float *xp = x.data_ptr<float>(), *wp = wc.data_ptr<float>(), *bp = bc.data_ptr<float>();
  float* op = out.data_ptr<float>();
  for (int64_t k = 0; k < num_q; ++k) {
    for (int64_t r = 0; r < rows; ++r) {
      const float* row = xp + (k * rows + r) * width;
      float sum = 0.0f;
#pragma omp simd reduction(+ : sum)  // lets this sum be reordered into vector lanes (needs -fopenmp-simd)
      for (int64_t j = 0; j < width; ++j) sum += row[j] * wp[k * width + j];
      op[k * rows + r] = sum + bp[k];
    }
  }
  return out;
}

// d loss / d head input, masked by the ReLU whose output x is: g [num_q, rows, 1] -> [num_q, rows, width].
Tensor head_input_grad(const Tensor& g, const Tensor& x, const Tensor& w) {
  const int64_t num_q = x.size(0), rows = x.size(1), width = x.size(2);
  Tensor out = at::empty({num_q, rows, width});
  const Tensor gc = g.contiguous(), wc = w.contiguous();
  const float *gp = gc.data_ptr<float>(), *xp = x.data_ptr<float>(), *wp = wc.data_ptr<float>();
  float* op = out.data_ptr<float>();
  for (int64_t k = 0; k < num_q; ++k) {
    for (int64_t r = 0; r < rows; ++r) {
      const float gr = gp[k * rows + r];
      const float* __restrict__ xr = xp + (k * rows + r) * width;
      const float* __restrict__ wk = wp + k * width;
      float* __restrict__ o = op + (k * rows + r) * width;
      for (int64_t j = 0; j < width; ++j) o[j] = xr[j] > 0.0f ? gr * wk[j] : 0.0f;
    }
  }
  return out;
}

// The head's weight gradient [num_q, width, 1]: sum over rows of x * g.
Tensor head_weight_grad(const Tensor& g, const Tensor& x) {
  const int64_t num_q = x.size(0), rows = x.size(1), width = x.size(2);
  Tensor out = at::zeros({num_q, width, 1});
  const Tensor gc = g.contiguous();
  const float *gp = gc.data_ptr<float>(), *xp = x.data_ptr<float>();
  float* op = out.data_ptr<float>();
  for (int64_t k = 0; k < num_q; ++k) {
    float* __restrict__ o = op + k * width;
    for (int64_t r = 0; r < rows; ++r) {
      const float gr = gp[k * rows + r];
      const float* __restrict__ xr = xp + (k * rows + r) * width;
      for (int64_t j = 0; j < width; ++j) o[j] += xr[j] * gr;
    }
  }
  return out;
}

// The compute-dtype weights: bfloat16 copies of the wide layers (wide[i] != 0), the parameters themselves otherwise.
std::vector<Tensor> compute_weights(TensorList params, at::IntArrayRef wide) {
  std::vector<Tensor> out;
  for (size_t i = 0; i < params.size(); ++i) out.push_back(wide[i] ? params[i].to(at::kBFloat16) : params[i]);
  return out;
}

// Policy MLP forward on x [rows, obs]: every layer's input in its compute dtype, and the head's output (float32).
std::vector<Tensor> policy_forward(const Tensor& obs, const std::vector<Tensor>& w, const std::vector<Tensor>& b,
                                   at::IntArrayRef wide, Tensor& head) {
  std::vector<Tensor> acts;
  Tensor x = obs;
  const size_t layers = w.size();
  for (size_t i = 0; i < layers; ++i) {
    x = in_dtype(x, w[i].scalar_type());
    acts.push_back(x);
    const bool relu = i + 1 < layers;
    if (wide[i]) {
      x = at::addmm(b[i], x, w[i].t());
      if (relu) x.relu_();
    } else {
      x = at::mm(x, w[i].t());
      add_bias_relu_(x, b[i], relu);
    }
  }
  head = x;
  return acts;
}

// Twin-Q forward on x [rows, obs + act]: every layer's input [num_q, rows, width] and the Q-values [num_q, rows, 1].
std::vector<Tensor> q_forward(const Tensor& input, const std::vector<Tensor>& w, const std::vector<Tensor>& b,
                              at::IntArrayRef wide, Tensor& q) {
  std::vector<Tensor> acts;
  Tensor x = input.expand({w[0].size(0), input.size(0), input.size(1)});
  const size_t layers = w.size();
  for (size_t i = 0; i < layers; ++i) {
    x = in_dtype(x, w[i].scalar_type());
    acts.push_back(x);
    const bool relu = i + 1 < layers;
    if (!relu && scalar_head(x, w[i])) {
      x = head_forward(x, w[i], b[i]);
    } else if (wide[i]) {
      x = at::baddbmm(b[i], x, w[i]);
      if (relu) x.relu_();
    } else {
      x = at::bmm(x, w[i]);
      add_bias_relu_(x, b[i], relu);
    }
  }
  q = x;
  return acts;
}

// Backpropagate d loss / d Q-values [num_q, rows, 1] through both critics: weight gradients then bias gradients.
std::vector<Tensor> q_grads(const std::vector<Tensor>& acts, Tensor g, const std::vector<Tensor>& w,
                            at::IntArrayRef wide) {
  const int64_t layers = static_cast<int64_t>(w.size());
  std::vector<Tensor> weight_grads(layers), bias_grads(layers);  // a bias gradient may come from the pass above
  for (int64_t i = layers - 1; i >= 0; --i) {
    const Tensor& x = acts[i];
    if (i == layers - 1 && i > 0 && scalar_head(x, w[i])) {
      const Tensor gf = in_dtype(g, at::kFloat);
      weight_grads[i] = head_weight_grad(gf, x);
      bias_grads[i] = gf.sum(1, true);
      g = head_input_grad(gf, x, w[i]);
      bias_grads[i - 1] = g.sum(1, true);
      continue;
    }
    g = in_dtype(g, wide[i] ? at::kBFloat16 : at::kFloat);
    weight_grads[i] = in_dtype(at::bmm(x.transpose(1, 2), g), at::kFloat);
    if (!bias_grads[i].defined()) bias_grads[i] = g.sum(1, true, at::kFloat);
    if (i > 0) {
      Tensor back = at::bmm(g, w[i].transpose(1, 2));
      if (is_float(back) && is_float(acts[i])) {
        bias_grads[i - 1] = relu_backward_(back, acts[i], true);
        g = back;
      } else {
        g = at::threshold_backward(back, acts[i], 0);
      }
    }
  }
  weight_grads.insert(weight_grads.end(), bias_grads.begin(), bias_grads.end());
  return weight_grads;
}

// Backpropagate d loss / d head output [rows, out] through the policy MLP: gradients in parameter order.
std::vector<Tensor> policy_grads(const std::vector<Tensor>& acts, Tensor g, const std::vector<Tensor>& w,
                                 at::IntArrayRef wide) {
  const int64_t layers = static_cast<int64_t>(w.size());
  std::vector<Tensor> grads(2 * layers);
  for (int64_t i = layers - 1; i >= 0; --i) {
    g = in_dtype(g, w[i].scalar_type());
    grads[2 * i] = in_dtype(g.t().mm(acts[i]), at::kFloat);
    if (!grads[2 * i + 1].defined()) grads[2 * i + 1] = g.sum(0, false, at::kFloat);
    if (i > 0) {
      Tensor back = g.mm(w[i]);
      if (is_float(back) && is_float(acts[i])) {
        grads[2 * i - 1] = relu_backward_(back, acts[i], true);
        g = back;
      } else {
        g = at::threshold_backward(back, acts[i], 0);
      }
    }
  }
  return grads;
}

// What the actor's half needs from the policy pass on obs (made in the critic's half), obs rows only.
struct Sample {
  std::vector<Tensor> acts;  // every policy layer's input, compute dtype
  Tensor action, std_, noise, in_range, log_prob;
};

struct Adam {  // one fused-Adam parameter group: parameters, both moments, step counters, hyperparameters
  TensorList params, exp_avg, exp_avg_sq, steps;
  double lr, beta1, beta2, eps;
};

// Flush denormals to zero for the Adam kernel only (as sac_fast.adam_step does, and why: see there).
struct FlushDenormal {
  FlushDenormal() { at::globalContext().setFlushDenormal(true); }
  ~FlushDenormal() { at::globalContext().setFlushDenormal(false); }
};

void adam_step(const Adam& adam, TensorList grads) {
  // The step counters are one-element float32 tensors: a TensorIterator add each would cost ~4 us.
  for (const Tensor& step : adam.steps) *step.data_ptr<float>() += 1.0f;
  FlushDenormal flush;
  at::_fused_adam_(adam.params, grads, adam.exp_avg, adam.exp_avg_sq, {}, adam.steps, adam.lr, adam.beta1,
                   adam.beta2, 0.0, adam.eps, false, false);
}

// Even entries of a policy parameter list (weight, bias, weight, ...) or the first half of a critic's (weights, then
// biases): the weights; the others: the biases.
std::vector<Tensor> policy_part(TensorList params, int64_t which) {
  std::vector<Tensor> out;
  for (size_t i = which; i < params.size(); i += 2) out.push_back(params[i]);
  return out;
}

std::vector<Tensor> critic_part(TensorList params, int64_t which) {
  const size_t half = params.size() / 2;
  return std::vector<Tensor>(params.begin() + which * half, params.begin() + (which + 1) * half);
}

// The critic's half: policy pass on [next_obs; obs], the soft target, the twin-Q regression gradients.
std::vector<Tensor> critic(const Tensor& obs, const Tensor& action, const Tensor& reward, const Tensor& next_obs,
                           const std::optional<Tensor>& discount, const Tensor& noise, TensorList policy_params,
                           TensorList q_params, TensorList target_params, at::IntArrayRef wide, double alpha,
                           double gamma, Tensor& q_loss, Sample& sample) {
  const int64_t n = obs.size(0), act_dim = action.size(1), rows = 2 * n;
  const auto pw = compute_weights(policy_part(policy_params, 0), wide);
  const auto pb = compute_weights(policy_part(policy_params, 1), wide);
  Tensor head;
  auto acts = policy_forward(at::cat({next_obs, obs}), pw, pb, wide, head);

  // Tanh-Gaussian sample and log-probability, log(1 - tanh^2 x) = 2(log 2 - x - softplus(-2x)).
  Tensor squashed = at::empty({rows, act_dim}), std_ = at::empty({rows, act_dim});
  Tensor in_range = at::empty({rows, act_dim}), log_prob = at::empty({rows});
  {
    const Tensor noise_c = noise.contiguous();
    const float* h = head.data_ptr<float>();
    const float* z = noise_c.data_ptr<float>();
    float *a = squashed.data_ptr<float>(), *s = std_.data_ptr<float>(), *m = in_range.data_ptr<float>();
    float* lp = log_prob.data_ptr<float>();
    const float constant = static_cast<float>(act_dim * (0.5 * std::log(2 * M_PI) + 2 * std::log(2.0)));
    for (int64_t r = 0; r < rows; ++r) {
      float sum = 0.0f;
      for (int64_t j = 0; j < act_dim; ++j) {
        const float mean = h[r * 2 * act_dim + j], raw = h[r * 2 * act_dim + act_dim + j];
        const float log_std = std::min(std::max(raw, kLogStdMin), kLogStdMax), sd = std::exp(log_std);
        const float eps = z[r * act_dim + j], pre = mean + sd * eps, x = -2.0f * pre;
        const float softplus = x > 20.0f ? x : std::log1p(std::exp(x));
        sum += 2.0f * (pre + softplus) - 0.5f * eps * eps - log_std;
        a[r * act_dim + j] = std::tanh(pre);
        s[r * act_dim + j] = sd;
        m[r * act_dim + j] = (raw >= kLogStdMin && raw <= kLogStdMax) ? 1.0f : 0.0f;
      }
      lp[r] = sum - constant;
    }
  }

  // Soft target from the target critic (no terminal states: always bootstrap).
  const auto tw = compute_weights(critic_part(target_params, 0), wide);
  const auto tb = compute_weights(critic_part(target_params, 1), wide);
  Tensor next_q;
  q_forward(at::cat({next_obs, squashed.narrow(0, 0, n)}, 1), tw, tb, wide, next_q);
  const auto qw = compute_weights(critic_part(q_params, 0), wide);
  const auto qb = compute_weights(critic_part(q_params, 1), wide);
  Tensor q;
  auto q_acts = q_forward(at::cat({obs, action}, 1), qw, qb, wide, q);
  const int64_t num_q = q.size(0);
  Tensor grad_q = at::empty({num_q, n, 1});
  q_loss = at::empty({});
  {
    const Tensor nq = in_dtype(next_q, at::kFloat).contiguous(), qc = in_dtype(q, at::kFloat).contiguous();
    const Tensor rc = reward.contiguous();
    const Tensor dc = discount.has_value() ? discount->contiguous() : Tensor();
    const float *nqp = nq.data_ptr<float>(), *qp = qc.data_ptr<float>(), *rp = rc.data_ptr<float>();
    const float* dp = discount.has_value() ? dc.data_ptr<float>() : nullptr;  // per row, else gamma
    const float* lp = log_prob.data_ptr<float>();
    float* gp = grad_q.data_ptr<float>();
    double loss = 0.0;
    for (int64_t r = 0; r < n; ++r) {
      float min_next = nqp[r];
      for (int64_t k = 1; k < num_q; ++k) min_next = std::min(min_next, nqp[k * n + r]);
      const float d = dp ? dp[r] : static_cast<float>(gamma);
      const float backup = rp[r] + d * (min_next - static_cast<float>(alpha) * lp[r]);
      for (int64_t k = 0; k < num_q; ++k) {
        const float diff = qp[k * n + r] - backup;
        loss += static_cast<double>(diff) * diff;
        gp[k * n + r] = diff * (2.0f / static_cast<float>(n));
      }
    }
    q_loss.fill_(loss / static_cast<double>(n));
  }
  for (auto& x : acts) sample.acts.push_back(x.narrow(0, n, n));
  sample.action = squashed.narrow(0, n, n);
  sample.std_ = std_.narrow(0, n, n);
  sample.noise = noise.narrow(0, n, n);
  sample.in_range = in_range.narrow(0, n, n);
  sample.log_prob = log_prob.narrow(0, n, n);
  return q_grads(q_acts, grad_q, qw, wide);
}

// The actor's half, through the (updated) critic to the action only: the policy gradients.
std::vector<Tensor> actor(const Tensor& obs, const Sample& sample, TensorList policy_params, TensorList q_params,
                          at::IntArrayRef wide, double alpha, Tensor& policy_loss) {
  const int64_t n = obs.size(0), obs_dim = obs.size(1), act_dim = sample.action.size(1);
  const auto q_weights = critic_part(q_params, 0);
  const auto qw = compute_weights(q_weights, wide), qb = compute_weights(critic_part(q_params, 1), wide);
  Tensor q;
  auto q_acts = q_forward(at::cat({obs, sample.action}, 1), qw, qb, wide, q);
  const int64_t num_q = q.size(0), layers = static_cast<int64_t>(qw.size());

  // d loss / d Q: -1/n on the smaller critic of each row.
  Tensor g = at::zeros({num_q, n, 1});
  policy_loss = at::empty({});
  {
    const Tensor qc = in_dtype(q, at::kFloat).contiguous(), lpc = sample.log_prob.contiguous();
    const float *qp = qc.data_ptr<float>(), *lp = lpc.data_ptr<float>();
    float* gp = g.data_ptr<float>();
    double loss = 0.0;
    for (int64_t r = 0; r < n; ++r) {
      int64_t arg = 0;
      for (int64_t k = 1; k < num_q; ++k)
        if (qp[k * n + r] < qp[arg * n + r]) arg = k;
      loss += static_cast<float>(alpha) * lp[r] - qp[arg * n + r];
      gp[arg * n + r] = -1.0f / static_cast<float>(n);
    }
    policy_loss.fill_(loss / static_cast<double>(n));
  }
  for (int64_t i = layers - 1; i > 0; --i) {
    if (i == layers - 1 && scalar_head(q_acts[i], qw[i])) {
      g = head_input_grad(g, q_acts[i], qw[i]);
      continue;
    }
    g = in_dtype(g, qw[i].scalar_type());
    Tensor back = at::bmm(g, qw[i].transpose(1, 2));
    if (is_float(back) && is_float(q_acts[i])) {
      relu_backward_(back, q_acts[i], false);
      g = back;
    } else {
      g = at::threshold_backward(back, q_acts[i], 0);
    }
  }
  const Tensor grad_action =
      at::bmm(in_dtype(g, at::kFloat), q_weights[0].narrow(1, obs_dim, act_dim).transpose(1, 2)).sum(0).contiguous();

  // Through the tanh-Gaussian: d log_prob / d pre_tanh = 2 tanh(pre_tanh), d tanh / d pre_tanh = 1 - tanh^2.
  Tensor grad_head = at::empty({n, 2 * act_dim});
  {
    const Tensor a_c = sample.action.contiguous(), s_c = sample.std_.contiguous(), z_c = sample.noise.contiguous();
    const Tensor m_c = sample.in_range.contiguous();
    const float *ga = grad_action.data_ptr<float>(), *a = a_c.data_ptr<float>(), *s = s_c.data_ptr<float>();
    const float *z = z_c.data_ptr<float>(), *m = m_c.data_ptr<float>();
    float* out = grad_head.data_ptr<float>();
    const float grad_log_prob = static_cast<float>(alpha / static_cast<double>(n));
    for (int64_t r = 0; r < n; ++r) {
      for (int64_t j = 0; j < act_dim; ++j) {
        const int64_t k = r * act_dim + j;
        const float pre = ga[k] - ga[k] * a[k] * a[k] + a[k] * (2.0f * grad_log_prob);
        out[r * 2 * act_dim + j] = pre;
        out[r * 2 * act_dim + act_dim + j] = (pre * s[k] * z[k] - grad_log_prob) * m[k];
      }
    }
  }
  return policy_grads(sample.acts, grad_head, compute_weights(policy_part(policy_params, 0), wide), wide);
}

// FastSAC.update: critic step, actor step through the updated critic, temperature step (when alpha_* are given), target
// update. Parameters and optimiser state change in place; returns [q_loss, policy_loss, entropy].
std::vector<Tensor> update(const Tensor& obs, const Tensor& action, const Tensor& reward, const Tensor& next_obs,
                           const std::optional<Tensor>& discount, const Tensor& noise, at::IntArrayRef wide,
                           double gamma, double tau, const Tensor& log_alpha, double target_entropy,
                           TensorList policy_params, TensorList policy_exp_avg, TensorList policy_exp_avg_sq,
                           TensorList policy_steps, TensorList q_params,
                           TensorList q_exp_avg, TensorList q_exp_avg_sq, TensorList q_steps, TensorList target_params,
                           TensorList alpha_exp_avg, TensorList alpha_exp_avg_sq, TensorList alpha_steps,
                           at::ArrayRef<double> adam_hyper) {
  at::NoGradGuard no_grad;
  const double lr = adam_hyper[0], beta1 = adam_hyper[1], beta2 = adam_hyper[2], eps = adam_hyper[3];
  const double alpha = std::exp(log_alpha.item<double>());
  Tensor q_loss, policy_loss;
  Sample sample;
  const auto q_grad = critic(obs, action, reward, next_obs, discount, noise, policy_params, q_params, target_params,
                             wide, alpha, gamma, q_loss, sample);
  adam_step({q_params, q_exp_avg, q_exp_avg_sq, q_steps, lr, beta1, beta2, eps}, q_grad);
  const auto policy_grad = actor(obs, sample, policy_params, q_params, wide, alpha, policy_loss);
  adam_step({policy_params, policy_exp_avg, policy_exp_avg_sq, policy_steps, lr, beta1, beta2, eps}, policy_grad);
  double log_prob_sum = 0.0;
  const float* lp = sample.log_prob.data_ptr<float>();
  for (int64_t r = 0; r < sample.log_prob.numel(); ++r) log_prob_sum += lp[r];
  const double mean_log_prob = log_prob_sum / static_cast<double>(sample.log_prob.numel());
  if (!alpha_steps.empty()) {
    const Tensor log_alpha_list[] = {log_alpha};
    const Tensor grad[] = {at::full({}, -(mean_log_prob + target_entropy))};
    adam_step({log_alpha_list, alpha_exp_avg, alpha_exp_avg_sq, alpha_steps, lr, beta1, beta2, eps}, grad);
  }
  // Target critic: lerp_ towards the critic in plain loops (lerp's formula; its 10 calls cost ~20 us).
  const float weight = static_cast<float>(tau);
  for (size_t i = 0; i < target_params.size(); ++i) {
    float* __restrict__ t = target_params[i].data_ptr<float>();
    const float* __restrict__ q = q_params[i].data_ptr<float>();
    const int64_t n = target_params[i].numel();
    if (weight < 0.5f) {
      for (int64_t j = 0; j < n; ++j) t[j] += weight * (q[j] - t[j]);
    } else {
      for (int64_t j = 0; j < n; ++j) t[j] = q[j] - (q[j] - t[j]) * (1.0f - weight);
    }
  }
  return {q_loss, policy_loss, at::full({}, -mean_log_prob)};
}

// The discriminator's tanh: at::tanh costs ~3.5 ns an element on an AVX2 CPU, a seventh of an update and a third of
// the reward pass; this loop vectorises (with -fno-trapping-math) at ~0.8 ns. tanh x = 1 - 2 / (e^{2x} + 1) with
// e^y = 2^n e^r, n = round(y / ln 2), r = y - n ln 2 (ln 2 in two parts), e^r by its Taylor polynomial to r^6
// (|r| <= ln 2 / 2); near 0, where the quotient cancels, the odd series to x^7. Within 2e-7 of tanh everywhere;
// |x| > 9 is +-1 in float32.
inline float fast_tanh(float x) {
  float clamped = x < -9.0f ? -9.0f : x;
  clamped = clamped > 9.0f ? 9.0f : clamped;
  const float y = 2.0f * clamped;
  const float n = (y * 1.44269504088896341f + 12582912.0f) - 12582912.0f;  // round to nearest: + 1.5 * 2^23
  const float r = (y - n * 0.693145751953125f) - n * 1.428606765330187e-06f;
  float p = 1.0f / 720.0f;
  p = p * r + 1.0f / 120.0f;
  p = p * r + 1.0f / 24.0f;
  p = p * r + 1.0f / 6.0f;
  p = p * r + 0.5f;
  p = p * r + 1.0f;
  p = p * r + 1.0f;
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;  // 2^n
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  const float far = 1.0f - 2.0f / (p * scale + 1.0f);
  const float x2 = x * x;
  const float near = x + x * x2 * (-1.0f / 3.0f + x2 * (2.0f / 15.0f + x2 * (-17.0f / 315.0f)));
  return x2 < 0.00390625f ? near : far;  // |x| < 1/16
}

void check_float_contiguous(const Tensor& t, const char* name) {
  TORCH_CHECK(is_float(t) && t.is_contiguous(), name, " must be a contiguous float32 tensor");
}

// tanh(x) with autograd: the backward is at::tanh_backward on the saved output, itself differentiable, so the
// gradient penalty's double backward runs through it. In C++, where a Python autograd.Function's ~60 us a call
// would cost what the loop saves.
struct KernelTanh : public torch::autograd::Function<KernelTanh> {
  static Tensor forward(torch::autograd::AutogradContext* ctx, const Tensor& x) {
    const Tensor in = x.contiguous();
    check_float_contiguous(in, "x");
    Tensor out = at::empty_like(in);
    const float* __restrict__ a = in.data_ptr<float>();
    float* __restrict__ o = out.data_ptr<float>();
    const int64_t n = in.numel();
    for (int64_t i = 0; i < n; ++i) o[i] = fast_tanh(a[i]);
    ctx->save_for_backward({out});
    return out;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    return {at::tanh_backward(grads[0], ctx->get_saved_variables()[0])};
  }
};

Tensor kernel_tanh(const Tensor& x) { return KernelTanh::apply(x); }

// x += tanh(h) in place: a residual block's output in one pass.
void residual_tanh_(Tensor x, const Tensor& h) {
  check_float_contiguous(x, "x");
  check_float_contiguous(h, "h");
  TORCH_CHECK(x.sizes() == h.sizes(), "x and h must have the same shape");
  float* __restrict__ o = x.data_ptr<float>();
  const float* __restrict__ in = h.data_ptr<float>();
  const int64_t n = x.numel();
  for (int64_t i = 0; i < n; ++i) o[i] += fast_tanh(in[i]);
}

}  // namespace

TORCH_LIBRARY(smm_sac, m) {
  m.def("update(Tensor obs, Tensor action, Tensor reward, Tensor next_obs, Tensor? discount, Tensor noise, int[] wide, "
        "float gamma, float tau, Tensor log_alpha, float target_entropy, Tensor[] policy_params, "
        "Tensor[] policy_exp_avg, Tensor[] policy_exp_avg_sq, Tensor[] policy_steps, Tensor[] q_params, "
        "Tensor[] q_exp_avg, Tensor[] q_exp_avg_sq, Tensor[] q_steps, Tensor[] target_params, Tensor[] alpha_exp_avg, "
        "Tensor[] alpha_exp_avg_sq, Tensor[] alpha_steps, float[] adam_hyper) -> Tensor[]",
        &update);
  m.def("tanh(Tensor x) -> Tensor", &kernel_tanh);
  m.def("residual_tanh_(Tensor(a!) x, Tensor h) -> ()", &residual_tanh_);
}
