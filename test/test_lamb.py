"""LAMB against a plain numpy transcription of You et al. 2019, Algorithm 2."""

import io

import numpy as np
import pytest
import torch

from gnfactor_ros.model.config import OptimConfig
from gnfactor_ros.model.lamb import build_optimizer, Lamb


def reference_lamb(w, grads, *, lr, betas, eps, weight_decay, bias_correction=True,
                   max_weight_norm=None):
    """Apply the published update rule for each gradient in turn (numpy float64)."""
    w = np.array(w, dtype=np.float64)
    m, v = np.zeros_like(w), np.zeros_like(w)
    b1, b2 = betas
    for t, g in enumerate(grads, start=1):
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        m_hat, v_hat = (m / (1 - b1 ** t), v / (1 - b2 ** t)) if bias_correction else (m, v)
        r = m_hat / (np.sqrt(v_hat) + eps) + weight_decay * w
        w_norm, r_norm = np.linalg.norm(w), np.linalg.norm(r)
        if max_weight_norm is not None:
            w_norm = min(w_norm, max_weight_norm)
        trust = w_norm / r_norm if w_norm > 0 and r_norm > 0 else 1.0
        w = w - lr * trust * r
    return w


def run_lamb(w0, grads, **kwargs):
    p = torch.nn.Parameter(torch.tensor(w0, dtype=torch.float64))
    opt = Lamb([p], **kwargs)
    for g in grads:
        p.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
    return p.detach().numpy(), opt


def make_grads(shape, steps, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=shape) * (1 + t) for t in range(steps)]


def test_several_steps_match_the_published_rule():
    rng = np.random.default_rng(1)
    w0 = rng.normal(size=(3, 4))
    grads = make_grads((3, 4), 6)
    kwargs = dict(lr=0.01, betas=(0.9, 0.999), eps=1e-6, weight_decay=0.01)
    got, _ = run_lamb(w0, grads, **kwargs)
    want = reference_lamb(w0, grads, **kwargs)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert not np.allclose(got, w0, atol=1e-4)  # it did move


def test_peract_variant_matches_its_rule():
    # PerAct's optimizer: no bias correction, ||w|| clamped to 10 (w0 has norm > 10 here).
    w0 = np.full((4, 4), 5.0)
    grads = make_grads((4, 4), 4, seed=2)
    kwargs = dict(lr=0.05, betas=(0.9, 0.99), eps=1e-6, weight_decay=1e-3,
                  bias_correction=False, max_weight_norm=10.0)
    got, _ = run_lamb(w0, grads, **kwargs)
    np.testing.assert_allclose(got, reference_lamb(w0, grads, **kwargs), atol=1e-6)
    default = reference_lamb(w0, grads, lr=0.05, betas=(0.9, 0.99), eps=1e-6, weight_decay=1e-3)
    assert not np.allclose(got, default, atol=1e-3)


def test_zero_norm_parameter_uses_trust_ratio_one():
    g = np.array([0.5, -2.0, 3.0])
    got, _ = run_lamb(np.zeros(3), [g], lr=0.1, eps=1e-6)
    # Step 1: m_hat = g, v_hat = g^2, so r = g / (|g| + eps) and trust = 1.
    np.testing.assert_allclose(got, -0.1 * g / (np.abs(g) + 1e-6), atol=1e-12)


def test_zero_gradient_without_decay_does_not_move():
    w0 = np.array([1.0, 2.0])
    got, _ = run_lamb(w0, [np.zeros(2)], lr=0.1)
    np.testing.assert_array_equal(got, w0)


def test_weight_decay_changes_the_update():
    rng = np.random.default_rng(3)
    w0 = rng.normal(size=5)
    grads = make_grads(5, 3, seed=4)
    plain, _ = run_lamb(w0, grads, lr=0.01)
    decayed, _ = run_lamb(w0, grads, lr=0.01, weight_decay=0.5)
    assert np.abs(plain - decayed).max() > 1e-4
    np.testing.assert_allclose(
        decayed, reference_lamb(w0, grads, lr=0.01, betas=(0.9, 0.999), eps=1e-6,
                                weight_decay=0.5), atol=1e-6)


def test_parameters_without_gradient_are_skipped_and_sparse_raises():
    used = torch.nn.Parameter(torch.ones(3))
    frozen = torch.nn.Parameter(torch.ones(3))
    opt = Lamb([used, frozen], lr=0.1, weight_decay=0.1)
    used.grad = torch.ones(3)
    opt.step()
    assert torch.equal(frozen.detach(), torch.ones(3))
    assert frozen not in opt.state
    assert not torch.equal(used.detach(), torch.ones(3))

    emb = torch.nn.Embedding(4, 2, sparse=True)
    opt = Lamb(emb.parameters(), lr=0.1)
    emb(torch.tensor([1])).sum().backward()
    with pytest.raises(ValueError, match='sparse gradient'):
        opt.step()


def test_decreases_a_quadratic_loss():
    torch.manual_seed(0)
    target = torch.randn(8)
    w = torch.nn.Parameter(torch.randn(8))
    opt = Lamb([w], lr=0.02)

    def closure():
        opt.zero_grad()
        loss = ((w - target) ** 2).sum()
        loss.backward()
        return loss

    first = closure().item()
    for _ in range(150):
        last = opt.step(closure).item()
    assert last < 0.05 * first


def test_state_dict_round_trip():
    torch.manual_seed(0)
    grads = [torch.randn(2, 3) for _ in range(5)]
    a = torch.nn.Parameter(torch.randn(2, 3))
    b = torch.nn.Parameter(a.detach().clone())
    opt_a = Lamb([a], lr=0.01, weight_decay=0.01)
    for g in grads[:3]:
        a.grad = g.clone()
        opt_a.step()
    with torch.no_grad():
        b.copy_(a)
    opt_b = Lamb([b], lr=0.5)  # the loaded state must replace these hyperparameters
    # Through bytes, as a checkpoint: a live state_dict shares its moment tensors with opt_a.
    buffer = io.BytesIO()
    torch.save(opt_a.state_dict(), buffer)
    buffer.seek(0)
    opt_b.load_state_dict(torch.load(buffer))
    assert opt_b.param_groups[0]['lr'] == 0.01
    assert opt_b.state[b]['step'] == 3
    for g in grads[3:]:
        a.grad, b.grad = g.clone(), g.clone()
        opt_a.step()
        opt_b.step()
    torch.testing.assert_close(a.detach(), b.detach(), rtol=0, atol=0)


@pytest.mark.parametrize('kwargs, word', [
    (dict(lr=-1.0), 'lr=-1.0'),
    (dict(lr=float('nan')), 'lr=nan'),
    (dict(betas=(1.0, 0.999)), 'betas'),
    (dict(betas=(0.9, -0.1)), 'betas'),
    (dict(eps=-1e-8), 'eps'),
    (dict(weight_decay=-0.1), 'weight_decay'),
    (dict(max_weight_norm=0.0), 'max_weight_norm'),
])
def test_bad_hyperparameters_raise_naming_the_value(kwargs, word):
    with pytest.raises(ValueError, match=word):
        Lamb([torch.nn.Parameter(torch.ones(1))], **kwargs)


def test_build_optimizer_follows_the_config_variant():
    from gnfactor_ros.model.config import config_from_dict, load_config
    from gnfactor_ros.model.lamb import build_optimizer
    paper = load_config('paper').optim
    official = config_from_dict({'optim': {'bias_correction': False,
                                           'max_weight_norm': 10.0}}).optim
    w = torch.nn.Parameter(torch.ones(3))
    group = build_optimizer([w], paper).param_groups[0]
    assert (group['lr'], group['weight_decay'], group['bias_correction']) == (5e-4, 1e-6, True)
    assert group['max_weight_norm'] is None
    group = build_optimizer([w], official).param_groups[0]
    assert group['bias_correction'] is False and group['max_weight_norm'] == 10.0


def test_adamw_with_warmup_and_cosine_is_selectable():
    import math
    from gnfactor_ros.model.lamb import learning_rate
    config = OptimConfig(optimizer='adamw', schedule='cosine', warmup_steps=10,
                         final_lr_ratio=0.1, lr=1e-3, weight_decay=1e-4)
    optimizer = build_optimizer([torch.nn.Parameter(torch.ones(3))], config)
    assert isinstance(optimizer, torch.optim.AdamW)
    assert optimizer.param_groups[0]['weight_decay'] == 1e-4
    assert math.isclose(learning_rate(config, 1, 110), 1e-4)          # warmup 1/10
    assert math.isclose(learning_rate(config, 10, 110), 1e-3)         # peak
    assert math.isclose(learning_rate(config, 60, 110), 0.55e-3)      # half way down
    assert math.isclose(learning_rate(config, 110, 110), 1e-4)        # final_lr_ratio * lr
    rates = [learning_rate(config, s, 110) for s in range(10, 111)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))
    paper = OptimConfig()                                             # LAMB, constant
    assert isinstance(build_optimizer([torch.nn.Parameter(torch.ones(3))], paper), Lamb)
    assert learning_rate(paper, 1, 100) == learning_rate(paper, 100, 100) == paper.lr
    with pytest.raises(ValueError, match="optimizer='sgd'"):
        OptimConfig(optimizer='sgd')
    with pytest.raises(ValueError, match="schedule='step'"):
        OptimConfig(schedule='step')


def test_the_paper_config_keeps_lamb_and_the_cpu_config_uses_adamw():
    from gnfactor_ros.model.config import load_config
    paper, cpu = load_config('paper'), load_config('cpu')
    assert (paper.optim.optimizer, paper.optim.schedule) == ('lamb', 'constant')
    assert (cpu.optim.optimizer, cpu.optim.schedule) == ('adamw', 'cosine')
    assert paper.heads.action_features == 'global' and cpu.heads.action_features == 'local'
    assert (paper.augment.translation_m, paper.augment.yaw_deg) == (0.125, 45.0)
    assert (cpu.augment.translation_m, cpu.augment.yaw_deg) == (0.0, 0.0)   # demos cover it
