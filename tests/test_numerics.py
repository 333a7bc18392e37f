"""The hand-written numerics against their references (float64 wherever the library allows it).

* ``StackedAdam`` (+ per-member clipping) against ``torch.optim.Adam`` run on each member's slices;
* the fast tanh against ``torch.tanh`` (values, backward, ``gradcheck``) and ``StackedMLP`` against
  a per-member loop of plain matrix products;
* PPO's hand-written log-probabilities and entropies against ``torch.distributions``, and its
  samplers against the distributions they claim (chi-square / Kolmogorov-Smirnov at 10^5 draws);
* the orthogonal initialiser (``W W^T = gain^2 I`` over the smaller dimension, per member);
* ``RunningMeanStd`` against numpy's mean and variance of the whole stream, in any chunking.
"""

from __future__ import annotations

import contextlib
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats
from torch.distributions import Categorical, Normal

import assistrl
from assistrl.trainer import PPOConfig, PPOPopulation
from assistrl.trainer.nets import RunningMeanStd, StackedAdam, StackedMLP, _orthogonal, _Tanh, clip_grad_norm_per_member
from assistrl.trainer.rng import MemberRNG

F64 = torch.float64


@contextlib.contextmanager
def default_dtype(dtype):
    old = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        yield
    finally:
        torch.set_default_dtype(old)


def exact(actual, expected, rtol=1e-12, atol=1e-14):
    """float64 agreement to rounding (the reference's and ours differ only in operation order)."""
    torch.testing.assert_close(actual, expected, rtol=rtol, atol=atol)


# -- StackedAdam and per-member clipping -------------------------------------------------------------

P = 3
SHAPES = [(P, 4, 5), (P, 1, 5), (P, 2)]
LRS = [1e-3, 3e-4, 2e-2]


def _grads(params, noise):
    """A gradient that depends on the parameters (so that differences would compound)."""
    return [(j + 1) * p.detach() + n for j, (p, n) in enumerate(zip(params, noise))]


@pytest.mark.parametrize("betas,eps", [((0.9, 0.999), 1e-5), ((0.8, 0.99), 1e-8), ((0.5, 0.9), 1e-3)])
@pytest.mark.parametrize("max_norm", [None, 0.5])
@pytest.mark.parametrize("foreach", [False, True])
def test_stacked_adam_equals_torch_adam_per_member(betas, eps, max_norm, foreach):
    gen = torch.Generator().manual_seed(0)
    stacked = [torch.randn(s, generator=gen, dtype=F64).requires_grad_() for s in SHAPES]
    refs = [[p[i].detach().clone().requires_grad_() for p in stacked] for i in range(P)]
    opt = StackedAdam(stacked, torch.tensor(LRS, dtype=F64), betas=betas, eps=eps)
    ref_opts = [torch.optim.Adam(refs[i], lr=LRS[i], betas=betas, eps=eps, foreach=foreach) for i in range(P)]
    # members' gradients differ in scale, so that with clipping some members are clipped and some not
    scales = torch.tensor([0.1, 1.0, 10.0], dtype=F64)
    clipped = set()
    for _ in range(50):
        noise = [torch.randn(s, generator=gen, dtype=F64) * scales.view(-1, *[1] * (len(s) - 1)) for s in SHAPES]
        for p, g in zip(stacked, _grads(stacked, noise)):
            p.grad = g
        for i in range(P):
            for r, g in zip(refs[i], _grads(refs[i], [n[i] for n in noise])):
                r.grad = g
        if max_norm is not None:
            norms = clip_grad_norm_per_member(stacked, max_norm)
            ref_norms = torch.stack([torch.nn.utils.clip_grad_norm_(refs[i], max_norm) for i in range(P)])
            exact(norms, ref_norms)
            clipped |= {i for i in range(P) if ref_norms[i] > max_norm}
            for i in range(P):
                for p, r in zip(stacked, refs[i]):
                    exact(p.grad[i], r.grad)
        opt.step()
        for o in ref_opts:
            o.step()
    if max_norm is not None:
        assert clipped == set(range(P))  # every member's clipping was exercised
    for i in range(P):
        for j, (p, r) in enumerate(zip(stacked, refs[i])):
            exact(p.detach()[i], r.detach())
            state = ref_opts[i].state[r]
            exact(opt.m[j][i], state["exp_avg"])
            exact(opt.v[j][i], state["exp_avg_sq"])
    assert all(int(ref_opts[i].state[r]["step"]) == opt.t == 50 for i in range(P) for r in refs[i])


def test_stacked_adam_learning_rate_is_per_member_and_settable():
    """Changing one member's lr (PBT) changes only that member's trajectory, as a new torch Adam lr would."""
    gen = torch.Generator().manual_seed(1)
    w = torch.randn(P, 6, generator=gen, dtype=F64).requires_grad_()
    refs = [w[i].detach().clone().requires_grad_() for i in range(P)]
    opt = StackedAdam([w], torch.tensor(LRS, dtype=F64), eps=1e-8)
    ref_opts = [torch.optim.Adam([refs[i]], lr=LRS[i], eps=1e-8) for i in range(P)]
    for t in range(20):
        if t == 10:
            opt.lr[1] = 5e-2
            ref_opts[1].param_groups[0]["lr"] = 5e-2
        g = torch.randn(P, 6, generator=gen, dtype=F64)
        w.grad = g.clone()
        for i in range(P):
            refs[i].grad = g[i].clone()
        opt.step()
        for o in ref_opts:
            o.step()
    for i in range(P):
        exact(w.detach()[i], refs[i].detach())


def test_stacked_adam_skips_parameters_without_gradient():
    a = torch.randn(P, 3, dtype=F64).requires_grad_()
    b = torch.randn(P, 2, dtype=F64).requires_grad_()
    opt = StackedAdam([a, b], torch.tensor(LRS, dtype=F64))
    a0, b0 = a.detach().clone(), b.detach().clone()
    a.grad = torch.ones_like(a)
    opt.step()
    assert torch.equal(b.detach(), b0) and not opt.m[1].any() and not opt.v[1].any()
    assert not torch.equal(a.detach(), a0)


def test_member_state_round_trip_continues_identically():
    """A member's optimiser state copied into another slot makes that slot follow the same updates."""
    gen = torch.Generator().manual_seed(2)
    w = torch.randn(P, 4, generator=gen, dtype=F64).requires_grad_()
    opt = StackedAdam([w], torch.tensor(LRS, dtype=F64))
    for _ in range(5):
        w.grad = torch.randn(P, 4, generator=gen, dtype=F64)
        opt.step()
    opt.load_member_state(2, opt.member_state(0))
    with torch.no_grad():
        w[2] = w[0]
    for _ in range(5):
        g = torch.randn(P, 4, generator=gen, dtype=F64)
        g[2] = g[0]
        w.grad = g
        opt.step()
    assert torch.equal(w.detach()[2], w.detach()[0])


# -- tanh and the stacked MLP --------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_fast_tanh_forward_and_backward_equal_torch_tanh(dtype):
    special = [0.0, -0.0, 1e-300, -1e-20, 1e-10, 5e-8, 710.0, -710.0, math.inf, -math.inf]
    x = torch.cat([torch.linspace(-30, 30, 200_001, dtype=F64), torch.tensor(special, dtype=F64)]).to(dtype)
    eps = torch.finfo(dtype).eps
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    ya, yb = _Tanh.apply(xa), torch.tanh(xb)
    torch.testing.assert_close(ya, yb, rtol=0, atol=2 * eps)
    assert ((ya >= -1) & (ya <= 1)).all()
    up = torch.randn(x.shape, generator=torch.Generator().manual_seed(0), dtype=dtype)
    ya.backward(up)
    yb.backward(up)
    # d tanh = 1 - y^2: the forward's absolute error of <= 2 eps moves it by <= 4 eps |y|
    torch.testing.assert_close(xa.grad, xb.grad, rtol=0, atol=4 * eps * up.abs().max().item())
    assert torch.isnan(_Tanh.apply(torch.tensor([math.nan], dtype=dtype))).all()


def test_fast_tanh_gradcheck_float64():
    x = (3 * torch.randn(64, generator=torch.Generator().manual_seed(0), dtype=F64)).requires_grad_()
    assert torch.autograd.gradcheck(_Tanh.apply, (x,))
    assert torch.autograd.gradgradcheck(_Tanh.apply, (x,))


@pytest.mark.parametrize("activation,reference", [("tanh", torch.tanh), ("relu", torch.relu)])
def test_stacked_mlp_equals_per_member_networks(activation, reference):
    sizes = (5, 16, 8, 3)
    with default_dtype(F64):
        net = StackedMLP(P, sizes, activation, out_gain=0.5, generator=torch.Generator().manual_seed(0))
    x = torch.randn(P, 7, sizes[0], generator=torch.Generator().manual_seed(1), dtype=F64)
    out = net(x)
    out.pow(2).sum().backward()
    for i in range(P):
        ws = [w.detach()[i].clone().requires_grad_() for w in net.weights]
        bs = [b.detach()[i].clone().requires_grad_() for b in net.biases]
        h = x[i]
        for layer, (w, b) in enumerate(zip(ws, bs)):
            h = h @ w + b
            if layer < len(ws) - 1:
                h = reference(h)
        exact(out[i], h)
        h.pow(2).sum().backward()
        for w, ref in zip(net.weights, ws):
            exact(w.grad[i], ref.grad)
        for b, ref in zip(net.biases, bs):
            exact(b.grad[i], ref.grad)


# -- PPO's distributions -------------------------------------------------------------------------------

class _BoxEnv(gym.Env):
    """A trivial environment with a 3-dimensional continuous action (only its spaces are used)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


assistrl.register_assist("NumericsBox-v0", assistrl.Assist, lambda **kw: _BoxEnv(), overwrite=True)

_CFG = dict(steps_per_iteration=4, num_envs=1, num_minibatches=1, update_epochs=1)


@pytest.fixture(scope="module")
def discrete_pop():
    with PPOPopulation("Countdown-v0", population=2, config=PPOConfig(**_CFG), seed=0) as pop:
        yield pop


@pytest.fixture(scope="module")
def continuous_pop():
    with PPOPopulation("NumericsBox-v0", population=2, config=PPOConfig(**_CFG), seed=0) as pop:
        yield pop


def test_categorical_log_prob_and_entropy(discrete_pop):
    gen = torch.Generator().manual_seed(0)
    logits = 3 * torch.randn(2, 500, 6, generator=gen, dtype=F64)
    logits[0, :10, 0] += 200.0  # nearly deterministic rows: other probabilities ~ e^-200
    actions = torch.randint(0, 6, (2, 500), generator=gen)
    head = logits.log_softmax(-1)  # what _logp_all gives for a discrete actor
    dist = Categorical(logits=logits)
    exact(discrete_pop._logp(head, actions), dist.log_prob(actions))
    exact(discrete_pop._entropy(head), dist.entropy())


def test_categorical_head_is_log_softmax_of_actor(discrete_pop):
    x = torch.randn(2, 5, discrete_pop.obs_dim, generator=torch.Generator().manual_seed(0))
    head = discrete_pop._logp_all(x)
    torch.testing.assert_close(head, Categorical(logits=discrete_pop.actor(x)).logits)


def test_gaussian_log_prob_and_entropy(continuous_pop, monkeypatch):
    gen = torch.Generator().manual_seed(0)
    log_std = torch.nn.Parameter(torch.randn(2, 3, generator=gen, dtype=F64))
    monkeypatch.setattr(continuous_pop, "log_std", log_std)
    mean = torch.randn(2, 400, 3, generator=gen, dtype=F64)
    actions = mean + 2 * torch.randn(2, 400, 3, generator=gen, dtype=F64)
    dist = Normal(mean, log_std.detach().exp().unsqueeze(1))
    exact(continuous_pop._logp(mean, actions), dist.log_prob(actions).sum(-1))
    exact(continuous_pop._entropy(mean), dist.entropy().sum(-1))
    # and the gradient with respect to log_std (what the PPO loss trains) matches too
    (continuous_pop._logp(mean, actions).sum() + continuous_pop._entropy(mean).sum()).backward()
    ref = log_std.detach().clone().requires_grad_()
    d = Normal(mean, ref.exp().unsqueeze(1))
    (d.log_prob(actions).sum() + d.entropy().sum()).backward()
    exact(log_std.grad, ref.grad)


DRAWS = 100_000


def test_categorical_sampler_chi_square(discrete_pop, monkeypatch):
    probs = torch.tensor([[0.05, 0.15, 0.3, 0.5], [0.7, 0.01, 0.04, 0.25]], dtype=F64)
    head = probs.log().float().unsqueeze(1).expand(2, DRAWS, 4)
    monkeypatch.setattr(discrete_pop, "rng", MemberRNG(12345, [0, 1]))
    a = discrete_pop._sample(head)
    assert a.shape == (2, DRAWS) and a.dtype == torch.long
    assert a.min() >= 0 and a.max() <= 3
    for i in range(2):
        counts = torch.bincount(a[i], minlength=4).numpy()
        p = stats.chisquare(counts, DRAWS * probs[i].numpy()).pvalue
        assert p > 1e-3, (i, counts, p)


def test_categorical_sampler_never_picks_an_impossible_action(discrete_pop, monkeypatch):
    logits = torch.tensor([[[0.0, -math.inf, 1.0, 0.5]]]).expand(2, DRAWS, 4)
    monkeypatch.setattr(discrete_pop, "rng", MemberRNG(7, [0, 1]))
    a = discrete_pop._sample(logits.log_softmax(-1))
    assert set(a.unique().tolist()) == {0, 2, 3}


def _head_with_short_cdf() -> torch.Tensor:
    """A float32 head whose last action is impossible and whose cdf ends below ``1 - 2^-24`` (rounding)."""
    gen = torch.Generator().manual_seed(0)
    for _ in range(10_000):
        logits = torch.cat([2 * torch.randn(3, generator=gen), torch.tensor([-math.inf])])
        head = logits.log_softmax(-1)
        if head.exp().cumsum(-1)[-1] < 1 - 2**-24:
            return head.view(1, 1, 4).expand(2, 1, 4)
    pytest.skip("no float32 head with a cdf total below 1 - 2^-24 found")


def test_categorical_sampler_edges_of_the_uniform_draw(discrete_pop, monkeypatch):
    head = _head_with_short_cdf()
    largest_below_one = torch.tensor(1 - 2**-24, dtype=torch.float32)
    monkeypatch.setattr(discrete_pop.rng, "uniform", lambda *shape: largest_below_one.expand(2, *shape).clone())
    assert (discrete_pop._sample(head) != 3).all()
    # and a draw of exactly 0 must not pick an impossible first action
    monkeypatch.setattr(discrete_pop.rng, "uniform", lambda *shape: torch.zeros(2, *shape))
    assert (discrete_pop._sample(head.flip(-1)) != 0).all()


def test_gaussian_sampler_ks(continuous_pop, monkeypatch):
    gen = torch.Generator().manual_seed(0)
    log_std = torch.tensor([[-1.0, 0.0, 0.7], [0.3, -2.0, 0.0]])
    monkeypatch.setattr(continuous_pop, "log_std", torch.nn.Parameter(log_std))
    monkeypatch.setattr(continuous_pop, "rng", MemberRNG(54321, [0, 1]))
    mean = torch.randn(2, DRAWS, 3, generator=gen)
    with torch.no_grad():
        a = continuous_pop._sample(mean)
    z = ((a - mean) / log_std.exp().unsqueeze(1)).double().numpy()
    for i in range(2):
        for d in range(3):
            p = stats.kstest(z[i, :, d], "norm").pvalue
            assert p > 1e-3, (i, d, p)
    # the action dimensions are drawn independently
    corr = np.corrcoef(z[0].T)
    assert np.abs(corr - np.eye(3)).max() < 5 / math.sqrt(DRAWS)


# -- orthogonal initialisation -------------------------------------------------------------------------

@pytest.mark.parametrize("rows,cols", [(8, 64), (64, 64), (64, 4), (1, 5), (5, 1), (3, 3), (400, 300)])
def test_orthogonal_init(rows, cols):
    gain = 1.7
    with default_dtype(F64):
        w = _orthogonal(rows, cols, gain, torch.Generator().manual_seed(rows * 1000 + cols))
    assert w.shape == (rows, cols) and w.dtype == F64
    gram = w @ w.T if rows <= cols else w.T @ w
    exact(gram, gain**2 * torch.eye(min(rows, cols), dtype=F64))


def test_stacked_mlp_orthogonal_per_member():
    sizes = (8, 64, 64, 4)
    with default_dtype(F64):
        net = StackedMLP(4, sizes, out_gain=0.01, generator=torch.Generator().manual_seed(0))
    gains = [math.sqrt(2.0), math.sqrt(2.0), 0.01]
    for w, b, gain in zip(net.weights, net.biases, gains):
        assert w.dtype == F64 and not b.detach().any()
        k = min(w.shape[1:])
        for i in range(4):
            wi = w.detach()[i]
            gram = wi @ wi.T if wi.shape[0] <= wi.shape[1] else wi.T @ wi
            exact(gram, gain**2 * torch.eye(k, dtype=F64))
        # the members are initialised independently
        assert not torch.allclose(w[0], w[1])


# -- running mean and variance -------------------------------------------------------------------------

def _chunks(rng, n, max_size):
    edges, i = [0], 0
    while i < n:
        i = min(n, i + int(rng.integers(1, max_size + 1)))
        edges.append(i)
    return list(zip(edges[:-1], edges[1:]))


@pytest.mark.parametrize("loc", [0.0, 1e4])
def test_running_mean_std_equals_numpy_in_any_chunking(loc):
    rng = np.random.default_rng(0)
    n, dim = 2000, 4
    # members' streams differ in location and scale; a large common offset tests cancellation
    scale, shift = np.array([0.5, 2.0, 30.0]).reshape(P, 1, 1), np.arange(P).reshape(P, 1, 1)
    data = loc + shift + scale * rng.normal(size=(P, n, dim))
    ref_mean, ref_var = data.mean(1), data.var(1)
    chunkings = [[(0, n)], [(i, i + 1) for i in range(n)], _chunks(rng, n, 7), _chunks(rng, n, 300)]
    for chunks in chunkings:
        rms = RunningMeanStd(P, dim)
        for a, b in chunks:
            rms.update(torch.from_numpy(data[:, a:b]))
        rms.update(torch.from_numpy(data[:, :0]))  # an empty batch changes nothing
        np.testing.assert_allclose(rms.mean.numpy(), ref_mean, rtol=1e-12, atol=1e-12 * max(loc, 1.0))
        np.testing.assert_allclose(rms.var.numpy(), ref_var, rtol=1e-9)
        np.testing.assert_array_equal(rms.count.numpy(), np.full(P, n))


def test_running_mean_std_normalize():
    rms = RunningMeanStd(2, 3, clip=5.0)
    x = torch.randn(2, 50, 3, generator=torch.Generator().manual_seed(0), dtype=F64) * 4 + 1
    assert torch.equal(rms.normalize(x), (x / math.sqrt(1 + rms.eps)).clamp(-5, 5))  # before any update
    rms.update(x)
    expected = (x - x.mean(1, keepdim=True)) / (x.var(1, unbiased=False, keepdim=True) + rms.eps).sqrt()
    exact(rms.normalize(x), expected.clamp(-5, 5))
    assert rms.normalize(x.float()).dtype == torch.float32


# -- PPO's hand-written minibatch update (trainer/ppo_grad.py) against autograd -------------------------

def _autograd_ppo_loss(actor, critic, log_std, x, actions, logp_old, adv, ret, clip, vf, ent_coef, norm_adv):
    """The PPO loss as autograd differentiates it: StackedMLP's forward, log_softmax or the Gaussian's
    log-density written out, torch.minimum and clamp; returns the per-member terms."""
    head = actor(x)
    if log_std is None:
        lsm = head.log_softmax(-1)
        logp = lsm.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        entropy = -(lsm.exp() * lsm).sum(-1)
    else:
        z = (actions - head) * torch.exp(-log_std.unsqueeze(1))
        logp = (-0.5 * z.pow(2) - log_std.unsqueeze(1) - 0.5 * math.log(2 * math.pi)).sum(-1)
        entropy = (0.5 + 0.5 * math.log(2 * math.pi) + log_std).sum(-1).unsqueeze(1).expand(logp.shape)
    a = (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8) if norm_adv else adv
    ratio = (logp - logp_old).exp()
    pg = -torch.minimum(ratio * a, ratio.clamp(1 - clip, 1 + clip) * a).mean(1)
    v_loss = 0.5 * (critic(x).squeeze(-1) - ret).pow(2).mean(1)
    ent = entropy.mean(1)
    return pg, v_loss, ent, pg + vf * v_loss - ent_coef * ent


def _ppo_case(discrete, activation, seed, P=3, B=40, obs=5, n_act=4, hidden=(16, 8)):
    from assistrl.trainer.nets import StackedMLP
    gen = torch.Generator().manual_seed(seed)
    with default_dtype(F64):
        actor = StackedMLP(P, (obs, *hidden, n_act), activation, out_gain=0.5, generator=gen)
        critic = StackedMLP(P, (obs, *hidden, 1), activation, generator=gen)
    for p in [*actor.parameters(), *critic.parameters()]:  # biases away from 0, so their gradients matter
        p.data += 0.1 * torch.randn(p.shape, generator=gen, dtype=F64)
    log_std = None if discrete else torch.nn.Parameter(0.3 * torch.randn(P, n_act, generator=gen, dtype=F64))
    x = torch.randn(P, B, obs, generator=gen, dtype=F64)
    actions = (torch.randint(0, n_act, (P, B), generator=gen) if discrete
               else torch.randn(P, B, n_act, generator=gen, dtype=F64))
    with torch.no_grad():
        logp_now = _autograd_ppo_loss(actor, critic, log_std, x, actions, torch.zeros(P, B, dtype=F64),
                                      torch.ones(P, B, dtype=F64), torch.zeros(P, B, dtype=F64), 0.2, 0.5, 0.0,
                                      False)[0]
    # old log-probabilities: log ratios of +-0.5 (clipped on either side) and 0 (a tie of min's two sides)
    shift = torch.tensor([-0.5, 0.0, 0.5, 0.05], dtype=F64)[torch.randint(0, 4, (P, B), generator=gen)]
    params = [*actor.parameters(), *critic.parameters()] + ([] if discrete else [log_std])
    return actor, critic, log_std, x, actions, shift, params, gen, logp_now


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("norm_adv", [True, False])
def test_ppo_minibatch_gradient_equals_autograd(discrete, activation, norm_adv):
    from assistrl.trainer.ppo_grad import ppo_minibatch
    actor, critic, log_std, x, actions, shift, params, gen, _ = _ppo_case(discrete, activation, seed=1)
    P, B = x.shape[:2]
    # logp_old relative to the current log-probabilities, so the ratio is exp(-shift)
    with torch.no_grad():
        head = actor(x)
        if discrete:
            logp = head.log_softmax(-1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        else:
            z = (actions - head) * torch.exp(-log_std.unsqueeze(1))
            logp = (-0.5 * z.pow(2) - log_std.unsqueeze(1) - 0.5 * math.log(2 * math.pi)).sum(-1)
    logp_old = logp + shift
    adv = torch.randn(P, B, generator=gen, dtype=F64)
    adv[0, :3] = 0.0  # zero advantages: min's two sides tie outside the clip range too
    ret = torch.randn(P, B, generator=gen, dtype=F64)
    coefs = dict(clip=0.2, vf=0.7, ent_coef=0.03)
    pg, vl, ent, loss = _autograd_ppo_loss(actor, critic, log_std, x, actions, logp_old, adv, ret,
                                           coefs["clip"], coefs["vf"], coefs["ent_coef"], norm_adv)
    ref = torch.autograd.grad(loss.sum(), params)
    res = ppo_minibatch(actor._layers, critic._layers, log_std, activation, x, actions, logp_old, adv, ret,
                        coefs["clip"], coefs["vf"], coefs["ent_coef"], norm_adv)
    exact(res.policy_loss, pg.detach())
    exact(res.value_loss, vl.detach())
    exact(res.entropy, ent.detach())
    assert len(res.grads) == len(params)
    for g, r, p in zip(res.grads, ref, params):
        assert g.shape == p.shape
        exact(g, r)
    assert (res.clip_fraction > 0).all() and (res.clip_fraction < 1).all()  # both branches were exercised


def test_flat_params_are_views_and_adam_with_row_clipping_equals_torch_per_member():
    from assistrl.trainer.ppo_grad import FlatAdam, FlatParams, clip_rows_
    gen = torch.Generator().manual_seed(0)
    stacked = [torch.nn.Parameter(torch.randn(s, generator=gen, dtype=F64)) for s in SHAPES]
    before = [p.detach().clone() for p in stacked]
    flat = FlatParams(stacked)
    for p, b in zip(stacked, before):  # values kept, and every parameter now lives in the flat buffer
        exact(p.detach(), b)
        assert p.data.untyped_storage().data_ptr() == flat.flat.untyped_storage().data_ptr()
    stacked[1].data[2, 0, 3] = 7.0
    assert flat.flat[2, flat.offsets[1] + 3] == 7.0
    refs = [[p[i].detach().clone().requires_grad_() for p in stacked] for i in range(P)]
    opt = FlatAdam(flat, torch.tensor(LRS, dtype=F64))
    ref_opts = [torch.optim.Adam(refs[i], lr=LRS[i], eps=1e-5) for i in range(P)]
    scales = torch.tensor([0.1, 1.0, 10.0], dtype=F64)
    for _ in range(30):
        noise = [torch.randn(s, generator=gen, dtype=F64) * scales.view(-1, *[1] * (len(s) - 1)) for s in SHAPES]
        grad = flat.write_grad(_grads(stacked, noise))
        norms = clip_rows_(grad, 0.5)
        for i in range(P):
            for r, g in zip(refs[i], _grads(refs[i], [n[i] for n in noise])):
                r.grad = g
        ref_norms = torch.stack([torch.nn.utils.clip_grad_norm_(refs[i], 0.5) for i in range(P)])
        exact(norms, ref_norms)
        opt.step(grad)
        for o in ref_opts:
            o.step()
    for i in range(P):
        for j, (p, r) in enumerate(zip(stacked, refs[i])):
            exact(p.detach()[i], r.detach())
            exact(opt.m[j][i], ref_opts[i].state[r]["exp_avg"])
            exact(opt.v[j][i], ref_opts[i].state[r]["exp_avg_sq"])


def test_flat_adam_leaves_inactive_members_exactly_as_they_were():
    from assistrl.trainer.ppo_grad import FlatAdam, FlatParams
    gen = torch.Generator().manual_seed(3)
    stacked = [torch.nn.Parameter(torch.randn(s, generator=gen, dtype=F64)) for s in SHAPES]
    flat = FlatParams(stacked)
    opt = FlatAdam(flat, torch.tensor(LRS, dtype=F64))
    opt.step(torch.randn(flat.flat.shape, generator=gen, dtype=F64))
    w, m, v = flat.flat.clone(), opt.m_flat.clone(), opt.v_flat.clone()
    opt.step(torch.randn(flat.flat.shape, generator=gen, dtype=F64), torch.tensor([True, False, True]))
    for now, old in ((flat.flat, w), (opt.m_flat, m), (opt.v_flat, v)):
        assert torch.equal(now[1], old[1])
        assert not torch.equal(now[0], old[0]) and not torch.equal(now[2], old[2])
    assert opt.t == 2


@pytest.mark.parametrize("env", ["Countdown-v0", "NumericsBox-v0"])
def test_ppo_update_equals_the_autograd_update(env):
    """A whole update (2 epochs x 2 minibatches, float32) of a population, against the same loop through
    autograd, per-parameter clipping and StackedAdam on a copy of its parameters."""
    cfg = PPOConfig(steps_per_iteration=32, num_envs=2, num_minibatches=2, update_epochs=2, ent_coef=0.02)
    with PPOPopulation(env, population=3, config=cfg, seed=4) as pop:
        gen = torch.Generator().manual_seed(5)
        T, Pn, N, D = 16, 3, 2, pop.obs_dim
        obs = torch.randn(T, Pn, N, D, generator=gen)
        act = (torch.randint(0, int(pop.action_space.n), (T, Pn, N), generator=gen) if pop.discrete
               else torch.randn(T, Pn, N, pop.act_dim, generator=gen))
        logp = torch.randn(T, Pn, N, generator=gen) * 0.1 - 1.0
        adv, ret = torch.randn(T, Pn, N, generator=gen), torch.randn(T, Pn, N, generator=gen)
        ref = [p.detach().clone().requires_grad_() for p in pop.params]
        start_weights = [p.detach().clone() for p in pop.params]
        rng_state = pop.rng.state_dict()
        pop._update(obs, act, logp, adv, ret)
        # the reference: the same minibatches (the same member streams) through autograd
        pop.rng.load_state_dict(rng_state)
        opt = StackedAdam(ref, torch.full((Pn,), cfg.learning_rate, dtype=F64))
        n_a = len(list(pop.actor.parameters()))
        n_c = len(list(pop.critic.parameters()))
        actor = StackedMLP(Pn, pop.actor.sizes, cfg.activation)
        critic = StackedMLP(Pn, pop.critic.sizes, cfg.activation)
        actor._layers = tuple(zip(ref[:n_a // 2], ref[n_a // 2:n_a]))
        critic._layers = tuple(zip(ref[n_a:n_a + n_c // 2], ref[n_a + n_c // 2:n_a + n_c]))
        log_std = None if pop.discrete else ref[-1]
        B = T * N

        def flat(x):
            return x.transpose(0, 1).reshape(Pn, B, *x.shape[3:])
        f = [flat(t) for t in (obs, act, logp, adv, ret)]
        rows = torch.arange(Pn).unsqueeze(1)
        for _ in range(cfg.update_epochs):
            perm = pop.rng.permutation(B)
            e = [t[rows, perm] for t in f]
            for start in range(0, B, B // 2):
                idx = slice(start, start + B // 2)
                loss = _autograd_ppo_loss(actor, critic, log_std, *(t[:, idx] for t in e), cfg.clip_coef,
                                          cfg.vf_coef, cfg.ent_coef, cfg.norm_adv)[3]
                opt.zero_grad()
                loss.sum().backward()
                clip_grad_norm_per_member(ref, cfg.max_grad_norm)
                opt.step()
        for p, r in zip(pop.params, ref):
            torch.testing.assert_close(p.detach(), r.detach(), rtol=1e-4, atol=1e-5)
        for p, w0 in zip(pop.params, start_weights):  # every parameter was updated
            assert (p.detach() - w0).abs().max() > 1e-4


@pytest.mark.parametrize("env", ["Countdown-v0", "NumericsBox-v0"])
def test_joint_actor_critic_inference_equals_the_two_networks(env):
    """The rollout's one pass through the side-by-side / block-diagonal network gives the actor's head
    and the critic's value (to float32 rounding: the zero blocks only add exact zeros)."""
    cfg = PPOConfig(steps_per_iteration=4, num_envs=1, num_minibatches=1, update_epochs=1, hidden_sizes=(16, 8, 4))
    with PPOPopulation(env, population=3, config=cfg, seed=2) as pop:
        gen = torch.Generator().manual_seed(0)
        for p in pop.params:  # biases away from 0 too
            p.data += 0.1 * torch.randn(p.shape, generator=gen)
        x = torch.randn(3, 7, pop.obs_dim, generator=gen)
        head, value = pop._head_and_value(pop._joint_layers(), x)
        torch.testing.assert_close(head, pop._logp_all(x), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(value, pop.value(x), rtol=1e-5, atol=1e-6)
        assert value.shape == (3, 7)


@pytest.mark.parametrize("hidden", [(64, 64), (32,)])
def test_joint_inference_of_a_member_does_not_depend_on_the_members_beside_it(hidden):
    """Bit for bit: member 2's head and value through the joint network of a 4-member stack, and of a
    stack of itself alone or beside one other (the widths the rollout uses; 4 actions + the value
    is an output of 5, a width whose rounding would depend on the stack without the padding)."""
    cfg = PPOConfig(steps_per_iteration=4, num_envs=1, num_minibatches=1, update_epochs=1, hidden_sizes=hidden)
    with PPOPopulation("LunarLander-v3", population=4, config=cfg, seed=3) as pop:
        gen = torch.Generator().manual_seed(1)
        for p in pop.params:  # biases away from 0 too
            p.data += 0.1 * torch.randn(p.shape, generator=gen)
        x = torch.randn(4, 2, pop.obs_dim, generator=gen)
        joint = pop._joint_layers()
        head, value = pop._head_and_value(joint, x)
        for sl in (slice(s, s + n) for n in (1, 2, 3) for s in range(5 - n)):
            h, v = pop._head_and_value([(w[sl], b[sl]) for w, b in joint], x[sl])
            assert torch.equal(h, head[sl]) and torch.equal(v, value[sl]), sl


def test_concatenated_networks_equal_each_network_bit_for_bit():
    """``StackedMLP.concat`` (TD3's twin critics as one batched product): row ``k * P + i`` of one pass over
    the stack is member ``i`` of network ``k``, forward and in its weights' gradient, bit for bit."""
    P, B = 3, 5
    gens = [torch.Generator().manual_seed(s) for s in range(P)]
    nets = [StackedMLP(P, (6, 16, 8, 1), "relu", generator=gens) for _ in range(2)]
    both = StackedMLP.concat(nets)
    x = torch.randn(P, B, 6, generator=torch.Generator().manual_seed(9))
    out = both(x.repeat(2, 1, 1))
    out.sum().backward()
    for k, net in enumerate(nets):
        mine = net(x)
        mine.sum().backward()
        assert torch.equal(out[k * P:(k + 1) * P], mine)
        assert torch.equal(both(x, rows=slice(k * P, (k + 1) * P)), mine)
        for w_all, w in zip(both.weights, net.weights):
            assert torch.equal(w_all.grad[k * P:(k + 1) * P], w.grad)
    # the weights are copies: training the stack leaves the parts alone
    with torch.no_grad():
        both.weights[0].add_(1.0)
    assert not torch.equal(both.weights[0][:P], nets[0].weights[0])
    with pytest.raises(ValueError, match="same sizes"):
        StackedMLP.concat([nets[0], StackedMLP(P, (6, 4, 1))])


def test_grouped_adam_steps_each_row_with_its_members_learning_rate():
    """``StackedAdam(groups=K)`` over ``K`` stacks of ``P`` members equals one Adam per stack, and a
    member's state is its rows of every group."""
    P, K = 4, 2
    lr = torch.tensor([1e-3, 3e-3, 1e-2, 3e-2], dtype=torch.float64)
    parts = [torch.randn(P, 3, generator=torch.Generator().manual_seed(k)) for k in range(K)]
    stacked = torch.cat(parts).requires_grad_(True)
    alone = [p.clone().requires_grad_(True) for p in parts]
    opt = StackedAdam([stacked], lr, groups=K)
    opts = [StackedAdam([a], lr) for a in alone]
    for step in range(3):
        g = torch.randn(K * P, 3, generator=torch.Generator().manual_seed(100 + step))
        stacked.grad = g.clone()
        opt.step()
        for k, (a, o) in enumerate(zip(alone, opts)):
            a.grad = g[k * P:(k + 1) * P].clone()
            o.step()
    assert torch.equal(stacked.detach(), torch.cat([a.detach() for a in alone]))
    state = opt.member_state(2)
    assert torch.equal(state["m0"], torch.stack([o.m[0][2] for o in opts]))
    opt.load_member_state(0, state)
    assert torch.equal(opt.m[0][0], opts[0].m[0][2]) and torch.equal(opt.m[0][P], opts[1].m[0][2])
