"""PyTorch oracle for engine/optim (tests/engine/test_sgd.cpp).

usage: ref_sgd.py IN.safetensors OUT.safetensors

IN holds p0, c, d (float32) and metadata "configs", a JSON list of torch.optim.SGD keyword sets. For each config
k, the loss sum(c * p * p + d * p) is minimised in float32 with torch.optim.SGD; OUT gets "k.step1", "k.step10"
(the parameter after 1 and 10 steps) and "k.buf10" (the momentum buffer after 10 steps, when there is one).
"""
import json
import sys

import torch

import oracle_io


def main():
    tin, meta = oracle_io.load(sys.argv[1])
    c, d = torch.from_numpy(tin['c']), torch.from_numpy(tin['d'])
    out = {}
    for k, cfg in enumerate(json.loads(meta['configs'])):
        p = torch.nn.Parameter(torch.from_numpy(tin['p0']).clone())
        opt = torch.optim.SGD([p], foreach=False, **cfg)
        for step in range(10):
            opt.zero_grad()
            (c * p * p + d * p).sum().backward()
            opt.step()
            if step == 0:
                out[f'{k}.step1'] = p.detach().clone()
        out[f'{k}.step10'] = p.detach().clone()
        buf = opt.state[p].get('momentum_buffer')
        if buf is not None:
            out[f'{k}.buf10'] = buf
    oracle_io.save(sys.argv[2], out)


if __name__ == '__main__':
    main()
