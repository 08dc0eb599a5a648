"""PyTorch oracle for the backbones (tests/models/test_backbones*.cpp).

Functions added by "models": randomize, eval_cases, train_cases, check_load. ("models2" may add its own; say so.)

usage:
  ref_models.py eval  SPEC.json OUTDIR   # per model: weights + inputs + eval-mode logits and descriptors
  ref_models.py train SPEC.json OUTDIR   # per model: weights + input + train-mode logits, descriptor, every
                                         # parameter gradient of a cross-entropy loss, updated running stats
  ref_models.py load  SPEC.json OUTDIR   # loads omniloc-written model files into torchvision (strict=True),
                                         # checks dtypes, runs them and writes the logits

SPEC.json: {"models": [{"arch": "resnet152", "classes": 9, "seed": 1,
                        "inputs": [[1, 128, 512], [2, 96, 160]]}, ...]} (eval/train)
Weights are torchvision's random init made test-worthy (architectures.md section 5): BN/affine parameters and
every bias randomised, running statistics calibrated with one train-mode pass (momentum 1), then perturbed, and
num_batches_tracked set to a random count (so the int64 round trip is checked).
"""
import copy
import json
import os
import sys

import numpy as np
import torch
import torchvision

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import oracle_io  # noqa: E402

torch.set_num_threads(2)


def _to_numpy_keep_0d(v):
    # oracle_io._to_numpy goes through np.ascontiguousarray, which turns a 0-d array (num_batches_tracked,
    # shape []) into shape [1]; keep the shape PyTorch has.
    if hasattr(v, 'detach'):
        v = v.detach().cpu().contiguous().numpy()
    a = np.asarray(v)
    return a.copy() if a.ndim == 0 else np.ascontiguousarray(a)


oracle_io._to_numpy = _to_numpy_keep_0d


def build(arch, classes):
    return getattr(torchvision.models, arch)(num_classes=classes)


def randomize(model, seed, calib_hw, gamma=(0.5, 1.5), mean_shift=0.05, var_scale=(0.8, 1.2),
              residual_gamma=None):
    """gamma: BN weight range; residual_gamma: range for the BN closing each ResNet residual branch (None: gamma);
    mean_shift: running-mean perturbation in running stds; var_scale: running-var factor range. The defaults are
    the original draw (train cases); eval cases pass a better-conditioned one (EVAL_DRAW)."""
    g = torch.Generator().manual_seed(seed)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)) and m.bias is not None:
                m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.05)
        last = set()  # the BN closing each residual branch
        if residual_gamma is not None:
            for m in model.modules():
                if isinstance(m, torchvision.models.resnet.Bottleneck):
                    last.add(id(m.bn3))
                elif isinstance(m, torchvision.models.resnet.BasicBlock):
                    last.add(id(m.bn2))
        for bn in bns:
            lo, hi = residual_gamma if id(bn) in last else gamma
            bn.weight.copy_(torch.rand(bn.weight.shape, generator=g) * (hi - lo) + lo)
            bn.bias.copy_(torch.randn(bn.bias.shape, generator=g) * 0.1)
        if bns:
            saved = [bn.momentum for bn in bns]
            for bn in bns:
                bn.momentum = 1.0
            model.train()
            model(torch.rand((2, 3) + tuple(calib_hw), generator=g))
            for bn, mo in zip(bns, saved):
                bn.momentum = mo
                bn.running_mean.add_(torch.randn(bn.running_mean.shape, generator=g) * mean_shift *
                                     bn.running_var.sqrt())
                bn.running_var.mul_(torch.rand(bn.running_var.shape, generator=g) * (var_scale[1] - var_scale[0]) +
                                    var_scale[0])
                bn.num_batches_tracked.fill_(int(torch.randint(1, 100000, (1,), generator=g)))
    model.eval()


def descriptor_hook(model):
    store = {}

    def hook(_m, _inp, out):
        store['d'] = torch.flatten(out, 1)
    model.avgpool.register_forward_hook(hook)
    return store


def state_dict_arrays(model):
    return {k: v for k, v in model.state_dict().items()}


# Eval draw: every parameter and buffer still random, but BN gammas in [0.5, 1.0], the BN closing each residual
# branch (bn3/bn2) in [0.1, 0.3] and running statistics only mildly perturbed. Measured (ResNet-152, seed 12,
# 1x3x128x512): with the original draw PyTorch float32 is 1.2e-4 relative off float64 and with gammas in [0.5, 1]
# alone still 2.8e-4: the rounding error grows by ~14% per bottleneck (1e-6 after layer1, 6e-4 at the end of
# layer3), because every block adds a full-size branch to the residual stream. With the branch-closing gammas
# small each block is close to identity plus a 10-30% branch (every weight still shows at that scale) and float32
# is 4.5e-6 off float64.
EVAL_DRAW = dict(gamma=(0.5, 1.0), mean_shift=0.02, var_scale=(0.9, 1.1), residual_gamma=(0.1, 0.3))
# The reference is computed in float64 from the float32 weights and inputs (exactly representable); the float32
# PyTorch run must agree with it to EVAL_F32_BOUND x max(1, max|ref|), a fifth of the test's 1e-4, or the draw is
# refused (ill-conditioned: a float32 engine could not be held to 1e-4 on it).
EVAL_F32_BOUND = 2e-5


def eval_cases(spec, out):
    for i, m in enumerate(spec['models']):
        torch.manual_seed(m['seed'])
        model = build(m['arch'], m['classes'])
        first = m['inputs'][0]
        randomize(model, m['seed'], first[1:], **EVAL_DRAW)
        tag = '%s_%d' % (m['arch'], i)
        oracle_io.save(os.path.join(out, tag + '.weights.safetensors'), state_dict_arrays(model))
        model64 = copy.deepcopy(model).double()  # before the hook is registered: deepcopy would carry it over
        model64.eval()
        store32 = descriptor_hook(model)
        store64 = descriptor_hook(model64)
        g = torch.Generator().manual_seed(m['seed'] + 1000)
        tensors = {}
        with torch.no_grad():
            for j, (n, h, w) in enumerate(m['inputs']):
                x = torch.rand((n, 3, h, w), generator=g)
                logits64 = model64(x.double())
                d64 = store64['d']
                logits32 = model(x)
                d32 = store32['d']
                for what, a, b in (('logits', logits32, logits64), ('descriptor', d32, d64)):
                    rel = ((a.double() - b).abs().max() / b.abs().max().clamp(min=1.0)).item()
                    print('%s input %d %s: float32 vs float64 PyTorch %.3g relative' % (m['arch'], j, what, rel))
                    if rel > EVAL_F32_BOUND:
                        raise SystemExit('%s seed %d input %d: ill-conditioned draw, float32 PyTorch %s %.3g '
                                         '(relative) off float64 (bound %g)' %
                                         (m['arch'], m['seed'], j, what, rel, EVAL_F32_BOUND))
                tensors['x%d' % j] = x
                tensors['logits%d' % j] = logits64.to(torch.float32)
                tensors['descriptor%d' % j] = d64.to(torch.float32)
        del model64
        oracle_io.save(os.path.join(out, tag + '.io.safetensors'), tensors)


def train_cases(spec, out):
    for i, m in enumerate(spec['models']):
        torch.manual_seed(m['seed'])
        model = build(m['arch'], m['classes'])
        n, h, w = m['inputs'][0]
        randomize(model, m['seed'], (h, w))
        tag = '%s_%d' % (m['arch'], i)
        oracle_io.save(os.path.join(out, tag + '.weights.safetensors'), state_dict_arrays(model))
        for mod in model.modules():
            if isinstance(mod, torch.nn.Dropout):
                mod.p = 0.0
        # The reference runs in float64. Some random draws are ill-conditioned (an activation within rounding
        # of a ReLU kink: ResNet-18 seed 6 at 64x96 gives float32 PyTorch gradients 3% off its float64 ones),
        # so the float32 run is checked against float64 too and the draw refused unless they agree to 1e-4:
        # then float64 is the oracle and any float32 engine should land within its tolerance.
        g = torch.Generator().manual_seed(m['seed'] + 2000)
        x = torch.rand((n, 3, h, w), generator=g)
        targets = torch.randint(0, m['classes'], (n,), generator=g)
        model32 = copy.deepcopy(model)
        model32.train()
        torch.nn.functional.cross_entropy(model32(x), targets).backward()
        model = model.double()
        x = x.double()
        store = descriptor_hook(model)
        model.train()
        model.zero_grad()
        logits = model(x)
        loss = torch.nn.functional.cross_entropy(logits, targets)
        loss.backward()
        for (name, p), q in zip(model.named_parameters(), model32.parameters()):
            rel = ((q.grad.double() - p.grad).abs().max() / p.grad.abs().max().clamp(min=1e-3)).item()
            if rel > 1e-4:
                raise SystemExit('%s seed %d: ill-conditioned draw, float32 PyTorch gradient of %s is %.3g '
                                 '(relative) off float64; choose another seed' % (m['arch'], m['seed'], name, rel))
        f32 = lambda t: t.detach().to(torch.float32)  # noqa: E731
        tensors = {'x': f32(x), 'targets': targets.to(torch.int64), 'logits': f32(logits),
                   'descriptor': f32(store['d']), 'loss': f32(loss.reshape([1]))}
        for name, p in model.named_parameters():
            tensors['grad.' + name] = f32(p.grad)
        for name, b in model.named_buffers():
            tensors['after.' + name] = b if b.dtype == torch.int64 else f32(b)
        oracle_io.save(os.path.join(out, tag + '.io.safetensors'), tensors)


def check_load(spec, out):
    for i, m in enumerate(spec['models']):
        tensors, meta = oracle_io.load(m['file'])
        model = build(meta['omniloc.arch'], int(meta['omniloc.num_classes']))
        sd = model.state_dict()
        for k, v in sd.items():
            want = np.int64 if v.dtype == torch.int64 else np.float32
            if tensors[k].dtype != want:
                raise SystemExit('%s: %s is %s, PyTorch has %s' % (m['file'], k, tensors[k].dtype, v.dtype))
        model.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()}, strict=True)
        model.eval()
        io, _ = oracle_io.load(m['input'])
        with torch.no_grad():
            logits = model(torch.from_numpy(io['x']))
        oracle_io.save(os.path.join(out, 'load_%d.safetensors' % i), {'logits': logits})


def main():
    mode, spec_path, out = sys.argv[1:4]
    with open(spec_path) as f:
        spec = json.load(f)
    {'eval': eval_cases, 'train': train_cases, 'load': check_load}[mode](spec, out)
    print('ok')


if __name__ == '__main__':
    main()
