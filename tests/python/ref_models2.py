"""PyTorch oracle for models2's tests (EfficientNetV2, ConvNeXt, the FLOP counter).

  ref_models2.py count OUT.json SIZES ARCH...      parameters (sum of p.numel()) and conv+linear MACs counted
                                                   by forward hooks (out_elems * in/groups * kh * kw, no bias)
                                                   for every ARCH at every size HxW (comma-separated), on the
                                                   meta device (shapes only, no arithmetic).
  ref_models2.py reference DIR SIZES ARCH...       random, well-conditioned weights (randomise(): every bias
                                                   and affine random, BN statistics calibrated at the first
                                                   size, then mildly perturbed); writes
                                                   DIR/ARCH.weights.safetensors (state_dict, float32, without
                                                   the num_batches_tracked counters) and
                                                   DIR/ARCH_HxW.io.safetensors (input, and float64 PyTorch's
                                                   logits and descriptor as float32). Refuses a draw on which
                                                   float32 PyTorch is > F32_BOUND off float64 or the outputs
                                                   exceed MAX_SCALE.

randomise, float64_copy and reference_outputs are also used by ref_checkpoints.py (the converter tests).
"""
import copy
import json
import os
import sys
import types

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


def residual_closing_norms(model):
    """The BatchNorm closing each residual branch (ResNet bn3 / bn2, the last BN of an MBConv, FusedMBConv or
    MobileNetV3 InvertedResidual that adds its input back)."""
    from torchvision.models import efficientnet, mobilenetv3, resnet
    out = set()
    for m in model.modules():
        if isinstance(m, resnet.Bottleneck):
            out.add(id(m.bn3))
        elif isinstance(m, resnet.BasicBlock):
            out.add(id(m.bn2))
        elif isinstance(m, (efficientnet.MBConv, efficientnet.FusedMBConv, mobilenetv3.InvertedResidual)):
            if m.use_res_connect:
                out.add(id(m.block[-1][1]))
    return out


def randomise(model, gen, calib_hw):
    """Random, well-scaled weights on which every branch matters.

    Weights: torchvision's init, except as commented below. Affines and biases: norm gammas U(0.8, 1.2) except the
    BN closing a residual branch, U(0.1, 0.3), betas and every conv / linear bias 0.1 N(0, 1), ConvNeXt layer_scale
    U(0.1, 0.3) (its 1e-6 init would hide a wrong branch). Then BN running statistics are calibrated in ONE eval-
    mode pass over a 2-image batch at the test size: a pre-hook on each BN sets its statistics from the input it
    actually receives (so each BN sees the output of the already-calibrated layers before it) and perturbs them
    mildly (mean + 0.02 std N(0, 1), var x U(0.9, 1.1)). Measured (EfficientNetV2-L at 128x512): the former draw (BN
    stats from a 64x96 train-mode pass, then gammas U(0.5, 1.5), var x U(0.5, 1.5)) gave outputs of 1e8..1e16; this
    one with every gamma in [0.8, 1.2] still grows the residual streams stage by stage (stage 7 std 77, logits 2e3,
    float32 PyTorch 1e-4 off float64, a draw the bound refuses); with the branch-closing gammas small every block is
    identity plus a 10-30 % branch, stage outputs stay std 0.5..1.6 and float32 is ~1e-6 off float64."""
    closing = residual_closing_norms(model)
    norms = (torch.nn.BatchNorm2d, torch.nn.LayerNorm)
    unnormalised = not any(isinstance(m, norms) for m in model.modules())
    logits_layer = [m for m in model.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        for m in model.modules():
            # Unit-gain weights where no norm layer rescales what follows: every Linear, and every conv of a
            # network without norms (AlexNet); gain 4 for the Linear giving the logits, so they are O(1..10).
            # torchvision's AlexNet init (variance 1/(3 fan_in) per layer) and MobileNetV3's N(0, 0.01)
            # classifier leave logits of 0.15..0.3, where max(1, max|ref|) makes the bound 5x looser than it reads.
            if isinstance(m, torch.nn.Linear) or (unnormalised and isinstance(m, torch.nn.Conv2d)):
                gain = 4.0 if m is logits_layer else 1.0
                fan_in = m.weight[0].numel()
                m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * gain * (2.0 / fan_in) ** 0.5)
            if isinstance(m, norms):
                lo, hi = (0.1, 0.3) if id(m) in closing else (0.8, 1.2)
                m.weight.copy_(torch.rand(m.weight.shape, generator=gen) * (hi - lo) + lo)
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
            elif isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)) and m.bias is not None:
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
            if hasattr(m, 'layer_scale'):
                m.layer_scale.copy_(torch.rand(m.layer_scale.shape, generator=gen) * 0.2 + 0.1)

        def calibrate(bn, inputs):
            x = inputs[0]
            mean = x.mean(dim=(0, 2, 3))
            var = x.var(dim=(0, 2, 3), unbiased=False)
            bn.running_mean.copy_(mean + 0.02 * var.sqrt() * torch.randn(mean.shape, generator=gen))
            bn.running_var.copy_(var * (torch.rand(var.shape, generator=gen) * 0.2 + 0.9))

        bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
        hooks = [bn.register_forward_pre_hook(calibrate) for bn in bns]
        model.eval()
        if bns:
            model(torch.rand((2, 3) + tuple(calib_hw), generator=gen))
        for h in hooks:
            h.remove()
    model.eval()


def _depthwise_by_taps(conv, x):
    """A depthwise convolution as a sum of kernel_h x kernel_w shifted, per-channel scaled copies of the input:
    PyTorch's CPU float64 path runs a depthwise conv one channel at a time (EfficientNetV2-L at 64x96: 115,000
    calls, 35 s); this is the same arithmetic, in float64, in a few vector ops per tap."""
    w = conv.weight
    c, kh, kw = w.shape[0], w.shape[2], w.shape[3]
    (sh, sw), (ph, pw) = conv.stride, conv.padding
    xp = torch.nn.functional.pad(x, (pw, pw, ph, ph))
    oh = (x.shape[2] + 2 * ph - kh) // sh + 1
    ow = (x.shape[3] + 2 * pw - kw) // sw + 1
    out = None
    for i in range(kh):
        for j in range(kw):
            tap = xp[:, :, i:i + sh * (oh - 1) + 1:sh, j:j + sw * (ow - 1) + 1:sw] * w[:, 0, i, j].view(1, c, 1, 1)
            out = tap if out is None else out + tap
    return out if conv.bias is None else out + conv.bias.view(1, c, 1, 1)


def float64_copy(model):
    """The model in float64 (from the float32 weights, exactly), eval mode, depthwise convs by taps."""
    model64 = copy.deepcopy(model).double().eval()
    for m in model64.modules():
        if isinstance(m, torch.nn.Conv2d) and m.groups > 1 and m.groups == m.in_channels == m.out_channels:
            if m.dilation != (1, 1) or m.padding_mode != 'zeros' or isinstance(m.padding, str):
                raise SystemExit('depthwise conv with dilation / padding mode not handled by the taps path')
            m.forward = types.MethodType(_depthwise_by_taps, m)
    return model64


def forward_with_descriptor(model, x):
    """Logits and the flattened global-average-pool output (the descriptor) of any of the backbones."""
    store = {}
    handle = model.avgpool.register_forward_hook(lambda _m, _i, out: store.update(d=torch.flatten(out, 1)))
    try:
        logits = model(x)
    finally:
        handle.remove()
    return logits, store['d']


# The reference is float64 PyTorch on the float32 weights and input; float32 PyTorch must agree with it to
# F32_BOUND x max(1, max|ref|) (a fifth of the tests' 1e-4) or the draw is refused as ill-conditioned, and the
# outputs must stay below MAX_SCALE (a 1e-4 relative bound on outputs of 1e8 says nothing about small terms).
F32_BOUND = 2e-5
MAX_SCALE = 1e3


def reference_outputs(model, model64, x, what):
    """(logits, descriptor) of float64 PyTorch as float32, after the conditioning checks; prints the margins."""
    with torch.no_grad():
        l32, d32 = forward_with_descriptor(model, x)
        l64, d64 = forward_with_descriptor(model64, x.double())
    for name, a, b in (('logits', l32, l64), ('descriptor', d32, d64)):
        scale = b.abs().max().item()
        rel = ((a.double() - b).abs().max() / max(1.0, scale)).item()
        print('%s %s: max|ref| %.3g, float32 PyTorch %.3g relative off float64' % (what, name, scale, rel))
        if rel > F32_BOUND or not scale < MAX_SCALE:
            raise SystemExit('%s: ill-conditioned draw, %s max|ref| %.3g, float32 PyTorch %.3g off float64 '
                             '(bounds %g, %g)' % (what, name, scale, rel, F32_BOUND, MAX_SCALE))
    return l64.to(torch.float32), d64.to(torch.float32)


def reference(out_dir, sizes, archs):
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    for i, arch in enumerate(archs):
        gen = torch.Generator().manual_seed(1234 + i)
        torch.manual_seed(1234 + i)
        model = getattr(torchvision.models, arch)(num_classes=9)
        randomise(model, gen, sizes[0])
        # num_batches_tracked (int64 scalars) are left out: they do not affect eval-mode outputs.
        state = {k: v for k, v in model.state_dict().items() if not k.endswith('num_batches_tracked')}
        oracle_io.save(os.path.join(out_dir, f'{arch}.weights.safetensors'), state)
        model64 = float64_copy(model)
        for h, w in sizes:
            x = torch.rand(1, 3, h, w, generator=gen)
            logits, descriptor = reference_outputs(model, model64, x, f'{arch} {h}x{w}')
            oracle_io.save(os.path.join(out_dir, f'{arch}_{h}x{w}.io.safetensors'),
                           {'input': x, 'logits': logits, 'descriptor': descriptor})
        del model64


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
