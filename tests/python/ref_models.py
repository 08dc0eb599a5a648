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


def randomize(model, seed, calib_hw):
    g = torch.Generator().manual_seed(seed)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)) and m.bias is not None:
                m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.05)
        for bn in bns:
            bn.weight.copy_(torch.rand(bn.weight.shape, generator=g) * 1.0 + 0.5)
            bn.bias.copy_(torch.randn(bn.bias.shape, generator=g) * 0.1)
        if bns:
            saved = [bn.momentum for bn in bns]
            for bn in bns:
                bn.momentum = 1.0
            model.train()
            model(torch.rand((2, 3) + tuple(calib_hw), generator=g))
            for bn, mo in zip(bns, saved):
                bn.momentum = mo
                bn.running_mean.add_(torch.randn(bn.running_mean.shape, generator=g) * 0.05 *
                                     bn.running_var.sqrt())
                bn.running_var.mul_(torch.rand(bn.running_var.shape, generator=g) * 0.4 + 0.8)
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


def eval_cases(spec, out):
    for i, m in enumerate(spec['models']):
        torch.manual_seed(m['seed'])
        model = build(m['arch'], m['classes'])
        first = m['inputs'][0]
        randomize(model, m['seed'], first[1:])
        tag = '%s_%d' % (m['arch'], i)
        oracle_io.save(os.path.join(out, tag + '.weights.safetensors'), state_dict_arrays(model))
        store = descriptor_hook(model)
        g = torch.Generator().manual_seed(m['seed'] + 1000)
        tensors = {}
        with torch.no_grad():
            for j, (n, h, w) in enumerate(m['inputs']):
                x = torch.rand((n, 3, h, w), generator=g)
                logits = model(x)
                tensors['x%d' % j] = x
                tensors['logits%d' % j] = logits
                tensors['descriptor%d' % j] = store['d']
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
