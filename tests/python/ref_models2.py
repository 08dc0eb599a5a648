"""PyTorch oracle for models2's tests (EfficientNetV2, ConvNeXt, the FLOP counter).

  ref_models2.py count OUT.json SIZES ARCH...      parameters (sum of p.numel()) and conv+linear MACs counted
                                                   by forward hooks (out_elems * in/groups * kh * kw, no bias)
                                                   for every ARCH at every size HxW (comma-separated), on the
                                                   meta device (shapes only, no arithmetic).
  ref_models2.py reference DIR SIZES ARCH...       random weights with randomised BN statistics and affines,
                                                   biases and ConvNeXt layer_scale; writes
                                                   DIR/ARCH.weights.safetensors (state_dict, float32, without
                                                   the num_batches_tracked counters) and
                                                   DIR/ARCH_HxW.io.safetensors (input, logits, descriptor).
"""
import json
import os
import sys

import torch
import torchvision

import oracle_io


def parse_sizes(text):
    return [tuple(int(v) for v in s.split('x')) for s in text.split(',')]


class _NoInit:
    """Turns torch.nn.init into no-ops while a model is built: the count needs shapes only, and initialising
    200 M parameters costs tens of seconds on a busy machine."""

    NAMES = ['kaiming_uniform_', 'kaiming_normal_', 'uniform_', 'normal_', 'trunc_normal_', 'zeros_', 'ones_',
             'constant_', 'xavier_uniform_', 'xavier_normal_']

    def __enter__(self):
        self.saved = {n: getattr(torch.nn.init, n) for n in self.NAMES}
        for n in self.NAMES:
            setattr(torch.nn.init, n, lambda t, *a, **k: t)

    def __exit__(self, *exc):
        for n, f in self.saved.items():
            setattr(torch.nn.init, n, f)


def count(out_path, sizes, archs):
    result = {}
    for arch in archs:
        with _NoInit():
            model = getattr(torchvision.models, arch)(num_classes=9)
        params = sum(p.numel() for p in model.parameters())
        model = model.to('meta').eval()
        macs = [0]

        def hook(module, inputs, output):
            if isinstance(module, torch.nn.Conv2d):
                k = module.kernel_size[0] * module.kernel_size[1]
                macs[0] += output.numel() * (module.in_channels // module.groups) * k
            else:
                macs[0] += output.numel() * module.in_features

        for m in model.modules():
            if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)):
                m.register_forward_hook(hook)
        entry = {'params': params, 'macs': {}}
        for h, w in sizes:
            macs[0] = 0
            with torch.no_grad():
                model(torch.empty(1, 3, h, w, device='meta'))
            entry['macs'][f'{h}x{w}'] = macs[0]
        result[arch] = entry
    with open(out_path, 'w') as f:
        json.dump(result, f)


def randomise(model, gen):
    """Random but well-scaled weights: calibrate BN statistics with one train-mode pass (stochastic depth off,
    momentum 1 so the running statistics are that batch's), then perturb them and every affine and bias, and
    set ConvNeXt's layer_scale to U(0.1, 1) so branch errors are not hidden by its 1e-6 init."""
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    if bns:
        sds = [m for m in model.modules() if isinstance(m, torchvision.ops.StochasticDepth)]
        saved_p = [m.p for m in sds]
        for m in sds:
            m.p = 0.0
        for m in bns:
            m.momentum = 1.0
        model.train()
        with torch.no_grad():
            model(torch.rand(2, 3, 64, 96, generator=gen))
        for m, p in zip(sds, saved_p):
            m.p = p
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.momentum = 0.1
                m.running_mean += 0.1 * torch.randn(m.running_mean.shape, generator=gen) * m.running_var.sqrt()
                m.running_var *= torch.rand(m.running_var.shape, generator=gen) + 0.5
                m.weight.copy_(torch.rand(m.weight.shape, generator=gen) + 0.5)
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
            elif isinstance(m, torch.nn.LayerNorm):
                m.weight.copy_(torch.rand(m.weight.shape, generator=gen) + 0.5)
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
            elif isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)) and m.bias is not None:
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
            if hasattr(m, 'layer_scale'):
                m.layer_scale.copy_(torch.rand(m.layer_scale.shape, generator=gen) * 0.9 + 0.1)
    model.eval()


def forward_with_descriptor(model, x):
    pooled = model.avgpool(model.features(x))
    descriptor = torch.flatten(pooled, 1)
    if isinstance(model, torchvision.models.ConvNeXt):
        logits = model.classifier(pooled)  # LayerNorm2d after the pool, then Flatten, Linear
    else:
        logits = model.classifier(descriptor)
    return logits, descriptor


def reference(out_dir, sizes, archs):
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    for i, arch in enumerate(archs):
        gen = torch.Generator().manual_seed(1234 + i)
        torch.manual_seed(1234 + i)
        model = getattr(torchvision.models, arch)(num_classes=9)
        randomise(model, gen)
        # num_batches_tracked (int64 scalars) are left out: they do not affect eval-mode outputs.
        state = {k: v for k, v in model.state_dict().items() if not k.endswith('num_batches_tracked')}
        oracle_io.save(os.path.join(out_dir, f'{arch}.weights.safetensors'), state)
        for h, w in sizes:
            x = torch.rand(1, 3, h, w, generator=gen)
            with torch.no_grad():
                logits, descriptor = forward_with_descriptor(model, x)
            oracle_io.save(os.path.join(out_dir, f'{arch}_{h}x{w}.io.safetensors'),
                           {'input': x, 'logits': logits, 'descriptor': descriptor})


def main():
    cmd, out, sizes, archs = sys.argv[1], sys.argv[2], parse_sizes(sys.argv[3]), sys.argv[4:]
    if cmd == 'count':
        count(out, sizes, archs)
    elif cmd == 'reference':
        reference(out, sizes, archs)
    else:
        raise SystemExit(f'unknown command {cmd}')


if __name__ == '__main__':
    main()
