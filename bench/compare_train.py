#!/usr/bin/python3
"""omniloc vs PyTorch: one training step, same machine, same run, one table (`bench/compare --train ...`).

The step is the paper's fine-tuning step on a batch: train mode (BatchNorm with batch statistics, dropout on),
cross-entropy over random labels of 9 classes, backward, SGD (momentum 0.9, lr 1e-3) step, zero_grad. For every
backbone and thread count each peer runs in its own process (so its peak RSS is its own), with the same warm-up
and run counts, and reports the median wall seconds per step and the median process CPU seconds per step (the
CPU figure is robust to other load on a shared machine, as long as the peer's own threads are not starved):

  pytorch  torchvision's model (random init), torch.set_num_threads(T), model.train(), torch.optim.SGD
  omniloc  `omniloc bench train --arch A --threads T --json` (its own random weights and inputs)

Columns: median s/step per peer, omniloc/PyTorch (below 1 = omniloc faster; wall and CPU), peak RSS (VmHWM, MiB)
per peer and omniloc/PyTorch. Issue 7's target: a ratio <= 0.5 in time and in peak memory.

  bench/compare --train [--archs mobilenet_v3_large,resnet152] [--threads 2] [--batch 16] [--runs 3]
                        [--warmup 3] [--markdown] [--json FILE]

Three warm-up steps by default: omniloc's storage arena still grows in the second and third steps (their
times 0.2-0.3 s above the later ones for ResNet-152), and PyTorch gets the same.
"""
import argparse
import datetime
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import compare  # noqa: E402  (the shared helpers: processes, load, commit, CPU model)

NUM_CLASSES = compare.NUM_CLASSES
DEFAULT_ARCHS = ['mobilenet_v3_large', 'resnet152']


def pytorch_train_worker(argv):
    ap = argparse.ArgumentParser(prog='compare_train.py _time_pytorch_train')
    for name in ('arch', 'shape'):
        ap.add_argument(f'--{name}', required=True)
    for name in ('seed', 'threads', 'warmup', 'runs'):
        ap.add_argument(f'--{name}', type=int, required=True)
    a = ap.parse_args(argv)
    import torch
    import torchvision
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    shape = [int(s) for s in a.shape.split(',')]
    model = getattr(torchvision.models, a.arch)(num_classes=NUM_CLASSES).train()
    sgd = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    g = torch.Generator().manual_seed(a.seed + 1)
    x = torch.rand(*shape, generator=g)
    y = torch.randint(0, NUM_CLASSES, (shape[0],), generator=g)

    def step():
        sgd.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(x), y)
        loss.backward()
        sgd.step()
        return loss.item()

    for _ in range(a.warmup):
        step()
    wall, cpu, losses = [], [], []
    for _ in range(a.runs):
        w0, c0 = time.perf_counter(), time.process_time()
        losses.append(step())
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    print(json.dumps({'peer': 'pytorch', 'torch': torch.__version__, 'threads': torch.get_num_threads(),
                      'min_s': min(wall), 'median_s': statistics.median(wall), 'max_s': max(wall), 'times_s': wall,
                      'cpu_median_s': statistics.median(cpu), 'cpu_times_s': cpu, 'loss_first': losses[0],
                      'loss_last': losses[-1], 'peak_rss_mb': compare.peak_rss_mib()}))


def parse_args(argv):
    ap = argparse.ArgumentParser(prog='bench/compare --train', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--omniloc', default=os.path.join(compare.REPO, 'build', 'bin', 'omniloc'))
    ap.add_argument('--archs', default=','.join(DEFAULT_ARCHS))
    ap.add_argument('--threads', default='2', help='comma-separated thread counts (default 2)')
    ap.add_argument('--peers', default='pytorch,omniloc', help='subset of pytorch,omniloc')
    ap.add_argument('--height', type=int, default=128)
    ap.add_argument('--width', type=int, default=512)
    ap.add_argument('--batch', type=int, default=16)
    ap.add_argument('--warmup', type=int, default=3)
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--markdown', action='store_true')
    ap.add_argument('--json', help='also write every measurement to this file')
    a = ap.parse_args(argv)
    a.archs = compare.parse_list(a.archs, 'archs')
    a.peers = compare.parse_list(a.peers, 'peers', ['pytorch', 'omniloc'])
    try:
        a.threads = [int(t) for t in compare.parse_list(a.threads, 'threads')]
    except ValueError:
        raise SystemExit(f'compare --train: --threads must be integers, got {a.threads}')
    if any(t < 1 for t in a.threads) or a.height <= 0 or a.width <= 0 or a.batch < 2 or a.runs < 1 \
            or a.warmup < 0 or a.seed < 0:
        raise SystemExit('compare --train: --threads, --height, --width, --runs must be positive, --batch >= 2, '
                         '--warmup and --seed >= 0')
    return a


def time_peer(peer, a, arch, threads):
    common = ['--threads', str(threads), '--warmup', str(a.warmup), '--runs', str(a.runs)]
    if peer == 'pytorch':
        shape = f'{a.batch},3,{a.height},{a.width}'
        return compare.run_json([sys.executable, os.path.abspath(__file__), '_time_pytorch_train', '--arch', arch,
                                 '--shape', shape, '--seed', str(a.seed), *common], f'pytorch {arch} train')
    return compare.run_json([a.omniloc, 'bench', 'train', '--arch', arch, '--batch', str(a.batch), '--height',
                             str(a.height), '--width', str(a.width), '--seed', str(a.seed + 1), *common, '--json'],
                            f'omniloc {arch} train')


def ratio(r, key):
    p, o = r.get('pytorch', {}).get(key), r.get('omniloc', {}).get(key)
    return o / p if p and o is not None else None


def print_table(rows, markdown):
    head = ['arch', 'threads', 'PyTorch s/step', 'omniloc s/step', 'omniloc/PyTorch', 'PyTorch CPU s',
            'omniloc CPU s', 'CPU ratio', 'PyTorch RSS MiB', 'omniloc RSS MiB', 'RSS ratio']
    lines = []
    for r in rows:
        pt, om = r.get('pytorch', {}), r.get('omniloc', {})
        lines.append([r['arch'], str(r['threads']), compare.fmt(pt.get('median_s'), '.3f'),
                      compare.fmt(om.get('median_s'), '.3f'), compare.fmt(ratio(r, 'median_s'), '.2f'),
                      compare.fmt(pt.get('cpu_median_s'), '.3f'), compare.fmt(om.get('cpu_median_s'), '.3f'),
                      compare.fmt(ratio(r, 'cpu_median_s'), '.2f'), compare.fmt(pt.get('peak_rss_mb'), '.0f'),
                      compare.fmt(om.get('peak_rss_mb'), '.0f'), compare.fmt(ratio(r, 'peak_rss_mb'), '.2f')])
    if markdown:
        print('| ' + ' | '.join(head) + ' |')
        print('|' + '---|' * len(head))
        for l in lines:
            print('| ' + ' | '.join(l) + ' |')
        return
    widths = [max(len(h), *(len(l[i]) for l in lines)) if lines else len(h) for i, h in enumerate(head)]
    for l in [head] + lines:
        print('  '.join(c.rjust(w) for c, w in zip(l, widths)))


def main():
    if len(sys.argv) > 1 and sys.argv[1] == '_time_pytorch_train':
        return pytorch_train_worker(sys.argv[2:])
    a = parse_args([s for s in sys.argv[1:] if s != '--train'])
    if 'omniloc' in a.peers and not os.access(a.omniloc, os.X_OK):
        raise SystemExit(f'compare --train: no omniloc binary at {a.omniloc} (build it, or pass --omniloc)')
    if 'pytorch' in a.peers:
        why = compare.probe_pytorch()
        if why:
            compare.log(f'pytorch skipped: torch/torchvision do not import ({why})')
            a.peers = [p for p in a.peers if p != 'pytorch']
    load_before = compare.load_average()
    rows = []
    for arch in a.archs:
        for threads in a.threads:
            row = {'arch': arch, 'threads': threads}
            for peer in a.peers:
                compare.log(f'{arch} {threads} thread(s): {peer}')
                try:
                    row[peer] = time_peer(peer, a, arch, threads)
                except RuntimeError as e:
                    row[peer] = {'error': str(e)}
                    compare.log(str(e))
            rows.append(row)
    meta = {'date': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'commit': compare.git_commit(), 'cpu': compare.cpu_model(), 'nproc': os.cpu_count(),
            'load_before': load_before, 'load_after': compare.load_average(),
            'shape': f'{a.batch}x3x{a.height}x{a.width}', 'warmup': a.warmup, 'runs': a.runs,
            'torch_version': next((r['pytorch'].get('torch') for r in rows if 'torch' in r.get('pytorch', {})), None)}
    b = '- ' if a.markdown else '# '
    print(f'{b}training step, batch {meta["shape"]}, SGD momentum 0.9; {meta["date"]}, commit {meta["commit"]}; '
          f'{meta["cpu"]} ({meta["nproc"]} CPUs); load average before {meta["load_before"]}, after '
          f'{meta["load_after"]}; {a.warmup} warm-up + {a.runs} timed steps per peer, medians; torch '
          f'{meta["torch_version"]}')
    if a.markdown:
        print()
    print_table(rows, a.markdown)
    if a.json:
        with open(a.json, 'w') as f:
            json.dump({'meta': meta, 'rows': rows}, f, indent=1)
    return 1 if any('error' in r.get(p, {}) for r in rows for p in a.peers) else 0


if __name__ == '__main__':
    sys.exit(main())
