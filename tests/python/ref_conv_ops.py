"""PyTorch oracle for tests/engine/test_conv2d.cpp, test_linear.cpp and test_pooling.cpp.

  ref_conv_ops.py conv|linear|pool OUT.safetensors

Writes every case of the family into one file: for case i the tensors `i.x`, `i.w`, ... (inputs), `i.y` (the
forward output), `i.gy` (a random upstream gradient) and `i.gx`, `i.gw`, `i.gb` (the gradients of sum(y * gy)).
The metadata entry `cases` is a JSON list of each case's parameters. Inputs are float32; the references are
computed in float64 from those same float32 values, so they carry no float32 rounding of their own.
"""
import json
import sys

import numpy as np
import torch
import torch.nn.functional as F

import oracle_io

# (name, N, Cin, H, W, Cout, (kh, kw), (sh, sw), (ph, pw), (dh, dw), groups, bias)
CONV_CASES = [
    ('basic 3x3 odd sizes', 1, 3, 17, 23, 5, (3, 3), (1, 1), (1, 1), (1, 1), 1, True),
    ('3x3 stride 2 odd input batch 3', 3, 7, 19, 21, 9, (3, 3), (2, 2), (1, 1), (1, 1), 1, True),
    ('dilation 2 groups 2', 2, 6, 15, 18, 8, (3, 3), (1, 1), (2, 2), (2, 2), 2, False),
    ('groups 4', 1, 8, 13, 33, 12, (3, 3), (1, 1), (1, 1), (1, 1), 4, True),
    ('groups 64 of 2, stride 2', 1, 128, 9, 17, 128, (3, 3), (2, 2), (1, 1), (1, 1), 64, False),
    ('resnext groups 64 of 4', 2, 256, 8, 20, 256, (3, 3), (1, 1), (1, 1), (1, 1), 64, False),
    ('depthwise 3x3 s1', 2, 24, 17, 37, 24, (3, 3), (1, 1), (1, 1), (1, 1), 24, True),
    ('depthwise 3x3 s2', 1, 16, 18, 33, 16, (3, 3), (2, 2), (1, 1), (1, 1), 16, False),
    ('depthwise 5x5 s1', 1, 20, 15, 40, 20, (5, 5), (1, 1), (2, 2), (1, 1), 20, True),
    ('depthwise 5x5 s2 batch 3', 3, 12, 21, 35, 12, (5, 5), (2, 2), (2, 2), (1, 1), 12, False),
    ('depthwise 7x7 s1', 1, 32, 12, 45, 32, (7, 7), (1, 1), (3, 3), (1, 1), 32, True),
    ('depthwise 7x7 s2', 1, 8, 16, 30, 8, (7, 7), (2, 2), (3, 3), (1, 1), 8, True),
    ('depthwise 3x3 dilation 2', 1, 8, 14, 20, 8, (3, 3), (1, 1), (2, 2), (2, 2), 8, False),
    ('1x1 s1 batch 3', 3, 17, 9, 13, 31, (1, 1), (1, 1), (0, 0), (1, 1), 1, True),
    ('1x1 s2', 1, 16, 15, 17, 32, (1, 1), (2, 2), (0, 0), (1, 1), 1, False),
    ('alexnet 11x11 s4 p2', 1, 3, 63, 95, 16, (11, 11), (4, 4), (2, 2), (1, 1), 1, True),
    ('convnext stem 4x4 s4', 2, 3, 32, 64, 24, (4, 4), (4, 4), (0, 0), (1, 1), 1, True),
    ('convnext downsample 2x2 s2', 1, 16, 8, 32, 24, (2, 2), (2, 2), (0, 0), (1, 1), 1, True),
    ('resnet stem 7x7 s2 p3', 1, 3, 33, 65, 8, (7, 7), (2, 2), (3, 3), (1, 1), 1, False),
    ('asymmetric 3x5 s(2,1) p(1,2) d(1,2)', 2, 5, 16, 21, 7, (3, 5), (2, 1), (1, 2), (1, 2), 1, True),
]

# (name, x shape, out features, bias)
LINEAR_CASES = [
    ('2-d with bias', (5, 7), 3, True),
    ('3-d no bias', (2, 3, 17), 9, False),
    ('one row', (1, 64), 33, True),
    ('classifier-like', (4, 300), 9, True),
]
# (name, M, K, N)
MATMUL_CASES = [('odd', 13, 17, 19), ('vector', 1, 5, 1), ('tall', 70, 3, 2)]

# (name, N, C, H, W, (kh, kw), (sh, sw), (ph, pw), ceil_mode)
MAXPOOL_CASES = [
    ('alexnet 3/2', 1, 3, 15, 63, (3, 3), (2, 2), (0, 0), False),
    ('resnet stem 3/2 p1', 2, 4, 17, 31, (3, 3), (2, 2), (1, 1), False),
    ('ceil mode 3/2', 1, 2, 14, 15, (3, 3), (2, 2), (0, 0), True),
    ('ceil mode 2/2', 1, 2, 13, 13, (2, 2), (2, 2), (0, 0), True),
    ('ceil mode 3/3 p1 (last window dropped)', 1, 2, 9, 10, (3, 3), (3, 3), (1, 1), True),
    ('non-square 2x3 s(1,2) p(1,1)', 2, 3, 7, 11, (2, 3), (1, 2), (1, 1), False),
]
# (name, N, C, H, W, out_h, out_w)
ADAPTIVE_CASES = [
    ('alexnet 3x15 -> 6x6', 1, 5, 3, 15, 6, 6),
    ('global 4x16 -> 1x1', 2, 3, 4, 16, 1, 1),
    ('7x9 -> 3x4', 1, 2, 7, 9, 3, 4),
    ('upsample 5x5 -> 7x3', 1, 2, 5, 5, 7, 3),
    ('column 10x1 -> 4x1', 1, 1, 10, 1, 4, 1),
]


def f32(*shape, gen):
    return torch.randn(*shape, generator=gen, dtype=torch.float32)


def backward_of(y64, gy, inputs):
    """Gradients of sum(y * gy) with respect to `inputs` (float64 leaves)."""
    (y64 * gy.double()).sum().backward()
    return [t.grad for t in inputs]


def conv(gen):
    out, meta = {}, []
    for i, (name, n, cin, h, w, cout, k, s, p, d, groups, bias) in enumerate(CONV_CASES):
        x = f32(n, cin, h, w, gen=gen)
        wt = f32(cout, cin // groups, k[0], k[1], gen=gen) * (1.0 / np.sqrt(cin // groups * k[0] * k[1]))
        b = f32(cout, gen=gen) if bias else None
        leaves = [x.double().requires_grad_(), wt.double().requires_grad_()]
        if bias:
            leaves.append(b.double().requires_grad_())
        y = F.conv2d(leaves[0], leaves[1], leaves[2] if bias else None, stride=s, padding=p, dilation=d,
                     groups=groups)
        gy = f32(*y.shape, gen=gen)
        grads = backward_of(y, gy, leaves)
        out.update({f'{i}.x': x, f'{i}.w': wt, f'{i}.y': y.float(), f'{i}.gy': gy, f'{i}.gx': grads[0].float(),
                    f'{i}.gw': grads[1].float()})
        if bias:
            out.update({f'{i}.b': b, f'{i}.gb': grads[2].float()})
        meta.append({'name': name, 'stride': s, 'pad': p, 'dilation': d, 'groups': groups, 'bias': bias})
    return out, meta


def linear(gen):
    out, meta = {}, []
    for i, (name, xshape, nout, bias) in enumerate(LINEAR_CASES):
        x = f32(*xshape, gen=gen)
        wt = f32(nout, xshape[-1], gen=gen)
        b = f32(nout, gen=gen) if bias else None
        leaves = [x.double().requires_grad_(), wt.double().requires_grad_()]
        if bias:
            leaves.append(b.double().requires_grad_())
        y = F.linear(leaves[0], leaves[1], leaves[2] if bias else None)
        gy = f32(*y.shape, gen=gen)
        grads = backward_of(y, gy, leaves)
        out.update({f'l{i}.x': x, f'l{i}.w': wt, f'l{i}.y': y.float(), f'l{i}.gy': gy, f'l{i}.gx': grads[0].float(),
                    f'l{i}.gw': grads[1].float()})
        if bias:
            out.update({f'l{i}.b': b, f'l{i}.gb': grads[2].float()})
        meta.append({'name': name, 'kind': 'linear', 'bias': bias})
    for i, (name, m, k, n) in enumerate(MATMUL_CASES):
        a, bm = f32(m, k, gen=gen), f32(k, n, gen=gen)
        leaves = [a.double().requires_grad_(), bm.double().requires_grad_()]
        y = leaves[0] @ leaves[1]
        gy = f32(m, n, gen=gen)
        ga, gb = backward_of(y, gy, leaves)
        out.update({f'm{i}.a': a, f'm{i}.b': bm, f'm{i}.y': y.float(), f'm{i}.gy': gy, f'm{i}.ga': ga.float(),
                    f'm{i}.gb': gb.float()})
        meta.append({'name': name, 'kind': 'matmul'})
    return out, meta


def pool(gen):
    out, meta = {}, []
    for i, (name, n, c, h, w, k, s, p, ceil) in enumerate(MAXPOOL_CASES):
        # A random permutation of distinct values: no ties, so the argmax (and the gradient) is unambiguous.
        x = (torch.randperm(n * c * h * w, generator=gen).float() * 0.01 - 3.0).reshape(n, c, h, w)
        xl = x.double().requires_grad_()
        y = F.max_pool2d(xl, k, s, p, ceil_mode=ceil)
        gy = f32(*y.shape, gen=gen)
        (gx,) = backward_of(y, gy, [xl])
        out.update({f'p{i}.x': x, f'p{i}.y': y.float(), f'p{i}.gy': gy, f'p{i}.gx': gx.float()})
        meta.append({'name': name, 'kind': 'max', 'kernel': k, 'stride': s, 'pad': p, 'ceil': ceil})
    for i, (name, n, c, h, w, oh, ow) in enumerate(ADAPTIVE_CASES):
        x = f32(n, c, h, w, gen=gen)
        xl = x.double().requires_grad_()
        y = F.adaptive_avg_pool2d(xl, (oh, ow))
        gy = f32(*y.shape, gen=gen)
        (gx,) = backward_of(y, gy, [xl])
        out.update({f'a{i}.x': x, f'a{i}.y': y.float(), f'a{i}.gy': gy, f'a{i}.gx': gx.float()})
        meta.append({'name': name, 'kind': 'adaptive', 'out': [oh, ow]})
    return out, meta


def main():
    mode, path = sys.argv[1], sys.argv[2]
    gen = torch.Generator().manual_seed({'conv': 1, 'linear': 2, 'pool': 3}[mode])
    tensors, meta = {'conv': conv, 'linear': linear, 'pool': pool}[mode](gen)
    oracle_io.save(path, tensors, {'cases': json.dumps(meta)})
    print(f'{mode}: {len(meta)} cases, {len(tensors)} tensors -> {path}')


if __name__ == '__main__':
    main()
