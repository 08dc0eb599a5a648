#!/usr/bin/python3
"""omniloc vs PyTorch, whole backbones, same machine, same run.

For every backbone and thread count: torchvision (Debian's PyTorch, eval mode, no_grad, torch.set_num_threads)
and `omniloc bench --json` (random weights, eval mode, no tape), batch 1 at 3x128x512 by default, each with
warm-up runs then timed runs; prints one table of median milliseconds and the ratio omniloc / PyTorch
(below 1 means omniloc is faster). --markdown prints the table as Markdown (for docs/performance.md).

  bench/compare_pytorch.py --omniloc build/bin/omniloc [--threads 1,2] [--archs a,b] [--runs 3] [--warmup 1]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

SIX = ['alexnet', 'resnet152', 'resnext101_64x4d', 'mobilenet_v3_large', 'efficientnet_v2_l', 'convnext_large']


def time_pytorch(arch, threads, h, w, batch, warmup, runs):
    import torch
    import torchvision
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = getattr(torchvision.models, arch)(num_classes=9).eval()
    x = torch.rand(batch, 3, h, w)
    times = []
    with torch.no_grad():
        for _ in range(warmup):
            model(x)
        for _ in range(runs):
            t0 = time.perf_counter()
            model(x)
            times.append((time.perf_counter() - t0) * 1e3)
    return {'median_ms': statistics.median(times), 'min_ms': min(times), 'max_ms': max(times)}


def time_omniloc(binary, arch, threads, h, w, batch, warmup, runs):
    cmd = [binary, 'bench', '--arch', arch, '--threads', str(threads), '--height', str(h), '--width', str(w),
           '--batch', str(batch), '--warmup', str(warmup), '--runs', str(runs), '--json']
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--omniloc', default=os.path.join(here, '..', 'build', 'bin', 'omniloc'))
    ap.add_argument('--archs', default=','.join(SIX))
    ap.add_argument('--threads', default='1,2')
    ap.add_argument('--height', type=int, default=128)
    ap.add_argument('--width', type=int, default=512)
    ap.add_argument('--batch', type=int, default=1)
    ap.add_argument('--warmup', type=int, default=1)
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--markdown', action='store_true')
    ap.add_argument('--json', help='also write every measurement to this file')
    a = ap.parse_args()
    if not os.access(a.omniloc, os.X_OK):
        sys.exit(f'compare_pytorch: no omniloc binary at {a.omniloc} (build it, or pass --omniloc)')

    rows = []
    for threads in [int(t) for t in a.threads.split(',')]:
        for arch in a.archs.split(','):
            pt = time_pytorch(arch, threads, a.height, a.width, a.batch, a.warmup, a.runs)
            om = time_omniloc(a.omniloc, arch, threads, a.height, a.width, a.batch, a.warmup, a.runs)
            rows.append({'arch': arch, 'threads': threads, 'pytorch': pt, 'omniloc': om,
                         'ratio': om['median_ms'] / pt['median_ms']})
            print(f'# {arch} threads={threads}: pytorch {pt["median_ms"]:.1f} ms, omniloc {om["median_ms"]:.1f} ms',
                  file=sys.stderr, flush=True)

    shape = f'{a.batch}x3x{a.height}x{a.width}'
    if a.markdown:
        print(f'| backbone ({shape}) | threads | PyTorch median ms | omniloc median ms | omniloc / PyTorch | omniloc GFLOP/s |')
        print('|---|---|---|---|---|---|')
        for r in rows:
            print(f'| {r["arch"]} | {r["threads"]} | {r["pytorch"]["median_ms"]:.1f} | {r["omniloc"]["median_ms"]:.1f} '
                  f'| {r["ratio"]:.2f} | {r["omniloc"]["gflops"]:.1f} |')
    else:
        print(f'{"backbone (" + shape + ")":<28} {"thr":>3} {"pytorch ms":>11} {"omniloc ms":>11} {"omni/pt":>8}')
        for r in rows:
            print(f'{r["arch"]:<28} {r["threads"]:>3} {r["pytorch"]["median_ms"]:>11.1f} '
                  f'{r["omniloc"]["median_ms"]:>11.1f} {r["ratio"]:>8.2f}')
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(rows, f, indent=1)


if __name__ == '__main__':
    main()
