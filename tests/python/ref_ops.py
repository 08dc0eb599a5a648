"""PyTorch oracle for the non-conv ops (tests/engine/test_ops_torch.cpp).

usage: ref_ops.py IN.safetensors OUT.safetensors

IN holds the inputs of many cases; its metadata key "cases" is a JSON list of {"name", "op", ...params}. Each
case's tensors are named "<name>.<input>", plus "<name>.gy", the upstream gradient. Everything is computed in
float64 from the float32 inputs (so the reference is the exact answer to the engine's float rounding), and OUT
gets "<name>.y", "<name>.grad.<input>" and for batch norm the updated "<name>.running_mean" / "running_var".
"""
import json
import sys

import torch
import torch.nn.functional as F
import torchvision

import oracle_io

UNARY = {
    'relu': torch.relu,
    'relu6': F.relu6,
    'hardswish': F.hardswish,
    'hardsigmoid': F.hardsigmoid,
    'silu': F.silu,
    'sigmoid': torch.sigmoid,
    'gelu': lambda x: F.gelu(x, approximate='none'),
}


def leaf(t):
    return torch.from_numpy(t).double().requires_grad_(True)


def run_case(case, tin, out):
    name, op = case['name'], case['op']
    get = lambda k: tin[name + '.' + k]
    grads = []  # (input name, leaf tensor)
    if op in UNARY:
        x = leaf(get('x'))
        y = UNARY[op](x)
        grads = [('x', x)]
    elif op in ('add', 'mul'):
        a, b = leaf(get('a')), leaf(get('b'))
        y = a + b if op == 'add' else a * b
        grads = [('a', a), ('b', b)]
    elif op == 'scale':
        x = leaf(get('x'))
        y = x * float(case['factor'])
        grads = [('x', x)]
    elif op in ('sum', 'mean'):
        x = leaf(get('x'))
        y = x.sum() if op == 'sum' else x.mean()
        grads = [('x', x)]
    elif op == 'batch_norm':
        x, w, b = leaf(get('x')), leaf(get('weight')), leaf(get('bias'))
        rm = torch.from_numpy(get('running_mean')).double()
        rv = torch.from_numpy(get('running_var')).double()
        y = F.batch_norm(x, rm, rv, w, b, training=bool(case['training']), momentum=float(case['momentum']),
                         eps=float(case['eps']))
        if 'residual' in case:  # ops::batch_norm_add_relu: relu(batch_norm(x) + residual) as one op
            r = leaf(get('residual'))
            y = torch.relu(y + r)
            grads.append(('residual', r))
        elif case.get('relu', False):  # ops::BatchNormOptions::relu: relu(batch_norm(x)) as one op
            y = torch.relu(y)
        out[name + '.running_mean'] = rm.float()
        out[name + '.running_var'] = rv.float()
        grads = [('x', x), ('weight', w), ('bias', b)] + grads
    elif op == 'layer_norm_channels':
        x, w, b = leaf(get('x')), leaf(get('weight')), leaf(get('bias'))
        # torchvision's LayerNorm2d: permute to NHWC, layer_norm over C, permute back.
        y = F.layer_norm(x.permute(0, 2, 3, 1), (x.shape[1],), w, b, float(case['eps'])).permute(0, 3, 1, 2)
        grads = [('x', x), ('weight', w), ('bias', b)]
    elif op == 'layer_norm':
        x, w, b = leaf(get('x')), leaf(get('weight')), leaf(get('bias'))
        y = F.layer_norm(x, (x.shape[-1],), w, b, float(case['eps']))
        grads = [('x', x), ('weight', w), ('bias', b)]
    elif op == 'softmax':
        x = leaf(get('x'))
        y = torch.softmax(x, dim=-1)
        grads = [('x', x)]
    elif op == 'log_softmax':
        x = leaf(get('x'))
        y = torch.log_softmax(x, dim=-1)
        grads = [('x', x)]
    elif op == 'cross_entropy':
        x = leaf(get('x'))
        targets = torch.from_numpy(get('targets').astype('int64'))
        y = torch.nn.CrossEntropyLoss()(x, targets)
        grads = [('x', x)]
    elif op == 'permute':
        x = leaf(get('x'))
        y = x.permute(*case['dims']).contiguous()
        grads = [('x', x)]
    elif op == 'stochastic_depth_eval':
        x = leaf(get('x'))
        y = torchvision.ops.stochastic_depth(x, float(case['p']), 'row', training=False)
        grads = [('x', x)]
    else:
        raise ValueError('unknown op ' + op)
    gy = torch.from_numpy(get('gy')).double().reshape(y.shape)
    y.backward(gy)
    out[name + '.y'] = y.detach().float()
    for k, t in grads:
        out[name + '.grad.' + k] = t.grad.float()


def main():
    tin, meta = oracle_io.load(sys.argv[1])
    out = {}
    for case in json.loads(meta['cases']):
        run_case(case, tin, out)
    oracle_io.save(sys.argv[2], out)


if __name__ == '__main__':
    main()
