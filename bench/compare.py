#!/usr/bin/python3
"""omniloc vs ONNX Runtime vs PyTorch: the six backbones, same machine, same run, one table.

For every backbone: torchvision's model (random init, seeded, 9 classes, eval mode) is exported once to ONNX
(torch.onnx.export, opset 17, fixed shape BATCHx3xHxW) and as a state_dict .safetensors (converted to an omniloc
model with `omniloc convert`), all cached under --cache and re-made only when missing. Then, for every thread
count, each peer is timed in its own process (so its peak RSS is its own), with the same warm-up and run counts:

  ort      onnxruntime-node (npm, installed once into --ort-prefix): intraOpNumThreads=T, interOpNumThreads=1,
           graphOptimizationLevel 'all', sequential execution (bench/ort_bench.mjs)
  pytorch  torchvision, torch.set_num_threads(T), torch.no_grad(), the exported weights
  omniloc  `omniloc bench --arch A --threads T --json` (its own random weights: the timing needs no file)

A peer that cannot be installed or imported is skipped, with the reason printed. Equal work is checked too:
`omniloc infer` on the converted model and ORT's session on the exported graph get the same input, and the table
gives max |logit difference| (ORT vs omniloc, PyTorch eager vs omniloc).

Columns: median ms per peer; omniloc/ORT and omniloc/PyTorch (below 1 = omniloc faster); omniloc's % of FP32
peak = 2 x MACs / median / (232 GFLOP/s x threads), MACs from omniloc's JSON; each peer's speed-up at T threads
over its own 1-thread median; each peer's peak RSS (VmHWM, MiB); omniloc's weights (params x 4 bytes, MiB).

  bench/compare [--archs a,b] [--threads 1,2] [--runs 3] [--warmup 1] [--rounds 1] [--markdown] [--json FILE]
                [--omniloc-args "--winograd lean"]   (passed to omniloc bench and infer)
  bench/compare --train ...    a training step instead, omniloc vs PyTorch (bench/compare_train.py, --train --help)
"""
import argparse
import datetime
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import time

SIX = ['alexnet', 'resnet152', 'resnext101_64x4d', 'mobilenet_v3_large', 'efficientnet_v2_l', 'convnext_large']
PEERS = ['ort', 'pytorch', 'omniloc']
ORT_PACKAGE = 'onnxruntime-node'
ORT_VERSION = '1.31.1'  # the version issue 7's reference figures were measured with
PEAK_GFLOPS_PER_CORE = 232.0  # FP32: 2 x 16-wide FMA per cycle at 3.6 GHz (issue 7's machine)
NUM_CLASSES = 9
EXPORT_FORMAT = 2  # bump when the export changes (2: BatchNorm statistics calibrated): older caches are redone
ONNX_OPSET = 17  # torch 1.13's newest; has LayerNormalization (ConvNeXt) and HardSwish (MobileNetV3)
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def log(msg):
    print(f'# {msg}', file=sys.stderr, flush=True)


def peak_rss_mib():
    """VmHWM of this process in MiB (the kernel's peak resident set size)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmHWM:'):
                return int(line.split()[1]) / 1024.0
    return -1.0


def summarize(times):
    return {'min_ms': min(times), 'median_ms': statistics.median(times), 'max_ms': max(times), 'times_ms': times}


# ---------------------------------------------------------------------------------------------------------------
# Worker: export one backbone (its own process, so the orchestrator never holds a model's weights)
# ---------------------------------------------------------------------------------------------------------------

def pool_bins(n_in, n_out):
    """[n_out, n_in] averaging matrix of adaptive_avg_pool with PyTorch's bins: [floor(i*in/out), ceil((i+1)*in/out))."""
    import torch
    m = torch.zeros(n_out, n_in)
    for i in range(n_out):
        start, end = (i * n_in) // n_out, -((-(i + 1) * n_in) // n_out)
        m[i, start:end] = 1.0 / (end - start)
    return m


def make_exportable(model, x):
    """Replaces every AdaptiveAvgPool2d whose output size does not divide its input (AlexNet's 6x6 pool sees 3x15
    at 128x512), which torch.onnx 1.13 refuses, by the same averages written as two matrix products."""
    import torch

    class AdaptiveAvgPoolAsMatmul(torch.nn.Module):
        def __init__(self, in_h, in_w, out_h, out_w):
            super().__init__()
            self.register_buffer('rows', pool_bins(in_h, out_h))       # [out_h, in_h]
            self.register_buffer('cols', pool_bins(in_w, out_w).t())   # [in_w, out_w]

        def forward(self, t):
            return torch.matmul(torch.matmul(self.rows, t), self.cols)

    seen = {}
    hooks = [m.register_forward_hook(lambda mod, inp, out, name=name: seen.__setitem__(name, inp[0].shape))
             for name, m in model.named_modules() if isinstance(m, torch.nn.AdaptiveAvgPool2d)]
    with torch.no_grad():
        model(x)
    for h in hooks:
        h.remove()
    replaced = []
    for name, shape in seen.items():
        parent_name, _, child = name.rpartition('.')
        parent = model.get_submodule(parent_name) if parent_name else model
        size = getattr(parent, child).output_size
        out_h, out_w = (size, size) if isinstance(size, int) else size
        in_h, in_w = shape[-2], shape[-1]
        out_h, out_w = out_h or in_h, out_w or in_w
        if in_h % out_h or in_w % out_w:
            setattr(parent, child, AdaptiveAvgPoolAsMatmul(in_h, in_w, out_h, out_w))
            replaced.append(f'{name}: {in_h}x{in_w} -> {out_h}x{out_w}')
    return replaced


def calibrate_batchnorm(model, shape, seed):
    """Sets every BatchNorm's running statistics to batch statistics of random inputs (cumulative average of two
    batches), so that eval-mode activations keep about unit scale. With torchvision's defaults (mean 0, var 1)
    MobileNetV3-L's logits come out near 1e-10 and the logits check would compare next to nothing."""
    import torch
    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None
    model.train()
    g = torch.Generator().manual_seed(seed + 2)
    with torch.no_grad():
        for _ in range(2 if bns else 0):
            model(torch.rand(2, *shape[1:], generator=g))
    for m in bns:
        m.momentum = 0.1
    model.eval()
    return len(bns)


def atomic_write(path, write):
    tmp = f'{path}.tmp{os.getpid()}'
    write(tmp)
    os.replace(tmp, path)


def export_worker(argv):
    ap = argparse.ArgumentParser(prog='compare.py _export')
    ap.add_argument('--arch', required=True)
    ap.add_argument('--shape', required=True, help='B,3,H,W')
    ap.add_argument('--seed', type=int, required=True)
    ap.add_argument('--dir', required=True)
    ap.add_argument('--what', default='state,onnx')
    a = ap.parse_args(argv)
    import numpy as np
    import torch
    import torchvision
    sys.path.insert(0, os.path.join(REPO, 'tests', 'python'))
    import oracle_io

    shape = [int(s) for s in a.shape.split(',')]
    what = a.what.split(',')
    torch.manual_seed(a.seed)
    model = getattr(torchvision.models, a.arch)(num_classes=NUM_CLASSES).eval()
    calibrated = calibrate_batchnorm(model, shape, a.seed)
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(a.seed + 1))
    meta_path = os.path.join(a.dir, 'meta.json')
    meta = json.load(open(meta_path)) if os.path.exists(meta_path) else {}
    if meta.get('format') != EXPORT_FORMAT:
        meta = {}
    meta.update({'format': EXPORT_FORMAT, 'arch': a.arch, 'shape': shape, 'seed': a.seed, 'torch': torch.__version__,
                 'batchnorms_calibrated': calibrated,
                 'torchvision': torchvision.__version__,
                 'params': sum(p.numel() for p in model.parameters())})
    if 'state' in what:
        # The reference input, PyTorch's eager logits on it, and the weights for `omniloc convert`.
        with torch.no_grad():
            logits = model(x)
        atomic_write(os.path.join(a.dir, 'input.npy'), lambda p: np.save(open(p, 'wb'), x.numpy()))
        atomic_write(os.path.join(a.dir, 'input.f32'), lambda p: x.numpy().astype('<f4').tofile(p))
        atomic_write(os.path.join(a.dir, 'pytorch_logits.f32'), lambda p: logits.numpy().astype('<f4').tofile(p))
        atomic_write(os.path.join(a.dir, 'state.safetensors'), lambda p: oracle_io.save(p, model.state_dict()))
        stats = {k: v for k, v in model.state_dict().items() if k.endswith(('running_mean', 'running_var'))}
        atomic_write(os.path.join(a.dir, 'batchnorm_stats.safetensors'), lambda p: oracle_io.save(p, stats))
    if 'onnx' in what:
        t0 = time.time()
        with torch.no_grad():
            reference = model(x)
        replaced = make_exportable(model, x)
        with torch.no_grad():
            patched_diff = (model(x) - reference).abs().max().item()
        atomic_write(os.path.join(a.dir, 'model.onnx'),
                     lambda p: torch.onnx.export(model, x, p, opset_version=ONNX_OPSET, input_names=['input'],
                                                 output_names=['logits'], do_constant_folding=True))
        meta.update({'onnx_opset': ONNX_OPSET, 'onnx_export_s': time.time() - t0, 'onnx_replaced': replaced,
                     'onnx_patch_max_abs_diff': patched_diff})
    atomic_write(meta_path, lambda p: json.dump(meta, open(p, 'w'), indent=1))


# ---------------------------------------------------------------------------------------------------------------
# Worker: time PyTorch (its own process, so its VmHWM is PyTorch's alone)
# ---------------------------------------------------------------------------------------------------------------

def pytorch_worker(argv):
    ap = argparse.ArgumentParser(prog='compare.py _time_pytorch')
    ap.add_argument('--arch', required=True)
    ap.add_argument('--shape', required=True)
    ap.add_argument('--seed', type=int, required=True)
    ap.add_argument('--threads', type=int, required=True)
    ap.add_argument('--warmup', type=int, required=True)
    ap.add_argument('--runs', type=int, required=True)
    ap.add_argument('--bn-stats', help='BatchNorm running statistics to load (.safetensors)')
    a = ap.parse_args(argv)
    import torch
    import torchvision
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    shape = [int(s) for s in a.shape.split(',')]
    model = getattr(torchvision.models, a.arch)(num_classes=NUM_CLASSES).eval()
    if a.bn_stats:
        # The exported BatchNorm statistics (a small file; calibrating here would raise this process's peak RSS),
        # so PyTorch runs the very numbers ORT and omniloc's check run.
        sys.path.insert(0, os.path.join(REPO, 'tests', 'python'))
        import oracle_io
        stats, _ = oracle_io.load(a.bn_stats)
        model.load_state_dict({k: torch.from_numpy(v) for k, v in stats.items()}, strict=False)
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(a.seed + 1))
    times = []
    with torch.no_grad():
        for _ in range(a.warmup):
            model(x)
        for _ in range(a.runs):
            t0 = time.perf_counter()
            model(x)
            times.append((time.perf_counter() - t0) * 1e3)
    r = {'peer': 'pytorch', 'torch': torch.__version__, 'threads': torch.get_num_threads(), **summarize(times),
         'peak_rss_mb': peak_rss_mib()}
    print(json.dumps(r))


# ---------------------------------------------------------------------------------------------------------------
# Orchestrator
# ---------------------------------------------------------------------------------------------------------------

PROCESS_TIMEOUT_S = 1800  # a hung peer must not hang the table; ConvNeXt-L's export takes ~3 min under load


def run(cmd, what, env=None):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=PROCESS_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f'{what} did not finish within {PROCESS_TIMEOUT_S} s')
    except OSError as e:
        raise RuntimeError(f'{what} could not start {cmd[0]}: {e.strerror}')


def brief(text):
    """A failed process's message: its first and last lines (a stack trace names the error first)."""
    lines = [l for l in text.strip().splitlines() if l.strip()]
    return ' | '.join(lines if len(lines) <= 6 else lines[:3] + ['...'] + lines[-2:])


def run_json(cmd, what, env=None):
    """Runs cmd, returns its stdout parsed as JSON; raises RuntimeError with the tail of stderr."""
    p = run(cmd, what, env)
    if p.returncode != 0:
        raise RuntimeError(f'{what} failed (exit {p.returncode}): {brief(p.stderr)}')
    out = p.stdout.strip()
    if not out:
        raise RuntimeError(f'{what} printed nothing')
    try:
        return json.loads(out)  # one (possibly pretty-printed) JSON document
    except json.JSONDecodeError:
        return json.loads(out.splitlines()[-1])  # log lines, then one JSON line


def run_quiet(cmd, what, env=None):
    p = run(cmd, what, env)
    if p.returncode != 0:
        raise RuntimeError(f'{what} failed (exit {p.returncode}): {brief(p.stderr or p.stdout)}')
    return p.stdout


def probe_pytorch():
    """None if torch and torchvision import, else why not."""
    p = subprocess.run([sys.executable, '-c', 'import torch, torchvision, numpy; print(torch.__version__)'],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return (p.stderr.strip().splitlines() or ['import failed'])[-1]
    return None


def ort_probe_cmd(prefix):
    script = ("const r = require('node:module').createRequire(process.argv[1] + '/package.json');"
              "const o = r('onnxruntime-node'); console.log(o.env.versions.node);")
    return ['node', '-e', script, prefix]


def ensure_ort(prefix):
    """Installs onnxruntime-node@ORT_VERSION into prefix once; returns (version, None) or (None, reason)."""
    if shutil.which('node') is None:
        return None, 'node is not installed (apt-get install nodejs npm)'
    p = subprocess.run(ort_probe_cmd(prefix), capture_output=True, text=True)
    if p.returncode == 0 and p.stdout.strip() == ORT_VERSION:
        return ORT_VERSION, None
    if shutil.which('npm') is None:
        return None, 'npm is not installed (apt-get install npm)'
    try:
        os.makedirs(prefix, exist_ok=True)
    except OSError as e:
        return None, f'cannot create {prefix}: {e.strerror}'
    log(f'installing {ORT_PACKAGE}@{ORT_VERSION} into {prefix} (npm, once)')
    # The package's postinstall may download CUDA provider binaries; the CPU ones are bundled, so skip it the
    # documented way (script/install.js: ONNXRUNTIME_NODE_INSTALL=skip, same as --onnxruntime-node-install=skip).
    env = dict(os.environ, ONNXRUNTIME_NODE_INSTALL='skip')
    i = subprocess.run(['npm', 'install', '--prefix', prefix, '--no-audit', '--no-fund', '--save-exact',
                        f'{ORT_PACKAGE}@{ORT_VERSION}'], capture_output=True, text=True, env=env)
    if i.returncode != 0:
        lines = [l for l in i.stderr.strip().splitlines() if 'complete log' not in l and 'verbose' not in l]
        why = '; '.join(lines[:3]) or f'exit {i.returncode}'
        return None, f'npm install {ORT_PACKAGE}@{ORT_VERSION} failed: {why}'
    p = subprocess.run(ort_probe_cmd(prefix), capture_output=True, text=True)
    if p.returncode != 0:
        return None, f'{ORT_PACKAGE} installed but does not load: ' + (p.stderr.strip().splitlines() or ['?'])[-1]
    return p.stdout.strip(), None


class Backbone:
    """One backbone's cache folder: exported ONNX, state_dict, converted omniloc model, input, PyTorch logits."""

    def __init__(self, cache, arch, shape, seed):
        self.arch, self.shape, self.seed = arch, shape, seed
        self.dir = os.path.join(cache, f'{arch}-{"x".join(map(str, shape))}-seed{seed}')

    def path(self, name):
        return os.path.join(self.dir, name)

    def missing(self, want_onnx):
        try:
            if self.meta().get('format') != EXPORT_FORMAT:
                return ['state', 'onnx'] if want_onnx else ['state']
        except (OSError, ValueError):
            return ['state', 'onnx'] if want_onnx else ['state']
        need = []
        if not all(os.path.exists(self.path(f)) for f in
                   ['state.safetensors', 'batchnorm_stats.safetensors', 'input.npy', 'input.f32',
                    'pytorch_logits.f32', 'meta.json']):
            need.append('state')
        if want_onnx and not os.path.exists(self.path('model.onnx')):
            need.append('onnx')
        return need

    def export(self, want_onnx):
        need = self.missing(want_onnx)
        if not need:
            return
        os.makedirs(self.dir, exist_ok=True)
        log(f'{self.arch}: exporting {" and ".join(need)} into {self.dir}')
        t0 = time.time()
        run_quiet([sys.executable, os.path.abspath(__file__), '_export', '--arch', self.arch,
                   '--shape', ','.join(map(str, self.shape)), '--seed', str(self.seed), '--dir', self.dir,
                   '--what', ','.join(need)], f'export of {self.arch}')
        log(f'{self.arch}: exported in {time.time() - t0:.0f} s')

    def omniloc_model(self, omniloc):
        """The state_dict converted by `omniloc convert`, redone when the omniloc binary or the state is newer."""
        out = self.path('model.omniloc.safetensors')
        if not os.path.exists(out) or os.path.getmtime(out) < max(os.path.getmtime(omniloc),
                                                                    os.path.getmtime(self.path('state.safetensors'))):
            tmp = out + f'.tmp{os.getpid()}.safetensors'
            run_quiet([omniloc, 'convert', '--arch', self.arch, '--in', self.path('state.safetensors'), '--out', tmp,
                       '--input-size', f'{self.shape[2]}x{self.shape[3]}'], f'omniloc convert of {self.arch}')
            os.replace(tmp, out)
        return out

    def meta(self):
        return json.load(open(self.path('meta.json')))


def read_f32(path):
    import numpy as np
    return np.fromfile(path, dtype='<f4')


def logits_check(bb, omniloc, ort_logits, threads, omniloc_args=''):
    """omniloc infer on the converted model vs ORT's and PyTorch's logits on the same input and weights."""
    import numpy as np
    model = bb.omniloc_model(omniloc)
    out = bb.path(f'omniloc_logits.t{threads}.npy')
    run_quiet([omniloc, 'infer', '--model', model, '--input', bb.path('input.npy'), '--logits', out, '--json',
               '--threads', str(threads), *shlex.split(omniloc_args)], f'omniloc infer of {bb.arch}')
    om = np.load(out).astype(np.float64).ravel()
    pt = read_f32(bb.path('pytorch_logits.f32')).astype(np.float64)
    r = {'max_abs_logit': float(np.abs(pt).max()),
         'pytorch_vs_omniloc': float(np.abs(pt - om).max()) if pt.shape == om.shape else None}
    if ort_logits is not None and os.path.exists(ort_logits):
        ort = read_f32(ort_logits).astype(np.float64)
        r['ort_vs_omniloc'] = float(np.abs(ort - om).max()) if ort.shape == om.shape else None
        r['ort_vs_pytorch'] = float(np.abs(ort - pt).max()) if ort.shape == pt.shape else None
    return r


def git_commit():
    """HEAD, marked when tracked files differ from it (the binary may then hold more than the commit)."""
    p = subprocess.run(['git', '-C', REPO, 'rev-parse', '--short', 'HEAD'], capture_output=True, text=True)
    if p.returncode != 0:
        return 'unknown'
    d = subprocess.run(['git', '-C', REPO, 'status', '--porcelain', '--untracked-files=no'], capture_output=True,
                       text=True)
    return p.stdout.strip() + (' + uncommitted changes' if d.stdout.strip() else '')


def load_average():
    with open('/proc/loadavg') as f:
        return ' '.join(f.read().split()[:3])


def cpu_model():
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return 'unknown'


def parse_list(text, what, allowed=None):
    items = [s.strip() for s in text.split(',') if s.strip()]
    if not items:
        raise SystemExit(f'compare: --{what} is empty')
    if allowed is not None:
        bad = [s for s in items if s not in allowed]
        if bad:
            raise SystemExit(f'compare: unknown --{what} {",".join(bad)} (choose from {",".join(allowed)})')
    return items


def main_args(argv):
    ap = argparse.ArgumentParser(prog='bench/compare', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--omniloc', default=os.path.join(REPO, 'build', 'bin', 'omniloc'), help='the omniloc binary')
    ap.add_argument('--archs', default=','.join(SIX), help='comma-separated backbones (default: the six)')
    ap.add_argument('--threads', default='1,2', help='comma-separated thread counts (default 1,2)')
    ap.add_argument('--peers', default=','.join(PEERS), help='comma-separated subset of ort,pytorch,omniloc')
    ap.add_argument('--height', type=int, default=128)
    ap.add_argument('--width', type=int, default=512)
    ap.add_argument('--batch', type=int, default=1)
    ap.add_argument('--warmup', type=int, default=1, help='untimed runs before timing, every peer (default 1)')
    ap.add_argument('--runs', type=int, default=3, help='timed runs, every peer; the median is reported (default 3)')
    ap.add_argument('--rounds', type=int, default=1,
                    help='times every peer runs, alternating the order (A B, B A, ...); the median of the rounds\' '
                         'medians is reported (default 1)')
    ap.add_argument('--seed', type=int, default=0, help='torch.manual_seed for the weights (input: seed + 1)')
    ap.add_argument('--cache', default=os.path.join(REPO, '.cache', 'compare'), help='exported models')
    ap.add_argument('--ort-prefix', default=os.path.join(REPO, '.cache', 'peers', 'ort'),
                    help='npm --prefix folder for onnxruntime-node')
    ap.add_argument('--omniloc-args', default='',
                    help='extra arguments for omniloc bench and infer, e.g. "--winograd lean" (default none)')
    ap.add_argument('--no-check', action='store_true', help='skip the logits check (omniloc infer vs ORT/PyTorch)')
    ap.add_argument('--markdown', action='store_true', help='print the table as Markdown')
    ap.add_argument('--json', help='also write every measurement to this file')
    a = ap.parse_args(argv)
    a.archs = parse_list(a.archs, 'archs')
    a.peers = parse_list(a.peers, 'peers', PEERS)
    try:
        a.threads = [int(t) for t in parse_list(a.threads, 'threads')]
    except ValueError:
        raise SystemExit(f'compare: --threads must be integers, got {a.threads}')
    if any(t < 1 for t in a.threads) or a.height <= 0 or a.width <= 0 or a.batch <= 0 or a.runs < 1 \
            or a.rounds < 1 or a.warmup < 0 or a.seed < 0:
        raise SystemExit('compare: --threads, --height, --width, --batch, --runs, --rounds must be positive, '
                         '--warmup and --seed >= 0')
    return a


def time_peer(peer, a, bb, threads, ort_logits_out):
    shape = ','.join(map(str, bb.shape))
    common = ['--threads', str(threads), '--warmup', str(a.warmup), '--runs', str(a.runs)]
    if peer == 'ort':
        cmd = ['node', os.path.join(HERE, 'ort_bench.mjs'), '--ort-prefix', a.ort_prefix, '--model',
               bb.path('model.onnx'), '--input', bb.path('input.f32'), '--shape', shape, *common]
        if ort_logits_out:
            cmd += ['--logits-out', ort_logits_out]
        return run_json(cmd, f'ORT on {bb.arch}')
    if peer == 'pytorch':
        stats = bb.path('batchnorm_stats.safetensors')
        return run_json([sys.executable, os.path.abspath(__file__), '_time_pytorch', '--arch', bb.arch, '--shape',
                         shape, '--seed', str(bb.seed), *common,
                         *(['--bn-stats', stats] if os.path.exists(stats) else [])], f'PyTorch on {bb.arch}')
    return run_json([a.omniloc, 'bench', '--arch', bb.arch, '--height', str(a.height), '--width', str(a.width),
                     '--batch', str(a.batch), '--classes', str(NUM_CLASSES), *common, '--json',
                     *shlex.split(a.omniloc_args)],
                    f'omniloc bench on {bb.arch}')


def combine_rounds(results):
    """One peer's rounds as one result: the median of the rounds' medians, the extremes, the highest peak RSS."""
    if len(results) == 1:
        return results[0]
    out = dict(results[0])
    out['median_ms'] = statistics.median(r['median_ms'] for r in results)
    out['rounds_median_ms'] = [r['median_ms'] for r in results]
    for key, pick in (('min_ms', min), ('max_ms', max), ('peak_rss_mb', max)):
        if all(key in r for r in results):
            out[key] = pick(r[key] for r in results)
    return out


def measure(a, peers, skipped):
    """Every (backbone, threads) row and every backbone's logits check."""
    rows, checks, info, bad_archs = [], {}, {}, {}
    shape = [a.batch, 3, a.height, a.width]
    for arch in a.archs:
        bb = Backbone(a.cache, arch, shape, a.seed)
        try:
            flops = run_json([a.omniloc, 'flops', '--arch', arch, '--height', str(a.height), '--width',
                              str(a.width), '--batch', str(a.batch), '--classes', str(NUM_CLASSES), '--json'],
                             f'omniloc flops --arch {arch}')
        except (RuntimeError, json.JSONDecodeError) as e:
            log(f'{arch}: skipped, omniloc does not know it: {e}')
            bad_archs[arch] = str(e)
            continue
        info[arch] = {'params': flops['params'], 'macs': flops['macs'], 'weights_mb': flops['params'] * 4 / 2**20}
        arch_peers = list(peers)
        need_export = ('ort' in arch_peers) or not a.no_check
        if need_export:
            try:
                if 'torch-missing' in skipped:
                    if bb.missing('ort' in arch_peers):
                        raise RuntimeError('PyTorch is needed to export it and is not available')
                else:
                    bb.export('ort' in arch_peers)
            except RuntimeError as e:
                log(f'{arch}: export failed, skipping ORT and the logits check: {e}')
                checks[arch] = {'error': str(e)}
                arch_peers = [p for p in arch_peers if p != 'ort']
        ort_logits = bb.path('ort_logits.f32') if 'ort' in arch_peers and not a.no_check else None
        if ort_logits and os.path.exists(ort_logits):
            os.remove(ort_logits)  # a stale one from an earlier run must not pass for this run's output
        for i, threads in enumerate(a.threads):
            row = {'arch': arch, 'threads': threads}
            rounds = {peer: [] for peer in arch_peers}
            # This host's speed drifts by 10-30 % over seconds (other tenants of the machine): with --rounds R
            # every peer runs R times, in the order A B, B A, A B, ... so that each sees the slow and the fast
            # spells alike, and the figure is the median of its rounds' medians.
            for rnd in range(a.rounds):
                order = arch_peers if rnd % 2 == 0 else arch_peers[::-1]
                for peer in order:
                    if rounds[peer] is None:
                        continue
                    try:
                        res = time_peer(peer, a, bb, threads, ort_logits if i == 0 and rnd == 0 else None)
                        rounds[peer].append(res)
                        log(f'{arch} threads={threads}: {peer} {res["median_ms"]:.1f} ms, '
                            f'peak RSS {res["peak_rss_mb"]:.0f} MiB' + (f' (round {rnd + 1})' if a.rounds > 1 else ''))
                    except (RuntimeError, json.JSONDecodeError, OSError) as e:
                        row[peer] = {'error': str(e)}
                        rounds[peer] = None
                        log(f'{arch} threads={threads}: {peer} FAILED: {e}')
            for peer, results in rounds.items():
                if results:
                    row[peer] = combine_rounds(results)
            rows.append(row)
        if not a.no_check and arch not in checks:
            try:
                checks[arch] = logits_check(bb, a.omniloc, ort_logits, max(a.threads), a.omniloc_args)
                meta = bb.meta()
                if meta.get('onnx_replaced'):
                    checks[arch]['onnx_replaced'] = meta['onnx_replaced']
                    checks[arch]['onnx_patch_max_abs_diff'] = meta.get('onnx_patch_max_abs_diff')
            except (RuntimeError, OSError, ValueError) as e:
                checks[arch] = {'error': str(e)}
                log(f'{arch}: logits check FAILED: {e}')
    return rows, checks, info, bad_archs


def derive(rows, info):
    """Ratios, % of peak and speed-ups over each peer's own 1-thread median."""
    def ms(r, peer):
        return r.get(peer, {}).get('median_ms')

    one = {r['arch']: r for r in rows if r['threads'] == 1}
    for r in rows:
        om, ort, pt = ms(r, 'omniloc'), ms(r, 'ort'), ms(r, 'pytorch')
        r['omniloc_over_ort'] = om / ort if om and ort else None
        r['omniloc_over_pytorch'] = om / pt if om and pt else None
        macs = r.get('omniloc', {}).get('macs', info[r['arch']]['macs'])
        r['omniloc_peak_pct'] = (200.0 * macs / (om * 1e-3) / (PEAK_GFLOPS_PER_CORE * 1e9 * r['threads'])
                                 if om else None)
        r['speedup'] = {}
        base = one.get(r['arch'])
        for peer in PEERS:
            if base is not None and r['threads'] != 1 and ms(r, peer) and ms(base, peer):
                r['speedup'][peer] = ms(base, peer) / ms(r, peer)


def fmt(v, spec, none='-'):
    return none if v is None else format(v, spec)


COLUMNS = [  # (plain-text header, Markdown header, width, value(row, info, checks))
    ('backbone', 'backbone', 18, lambda r, i, c: r['arch']),
    ('thr', 'threads', 3, lambda r, i, c: str(r['threads'])),
    ('ORT ms', 'ORT ms', 8, lambda r, i, c: fmt(r.get('ort', {}).get('median_ms'), '.1f')),
    ('PT ms', 'PyTorch ms', 8, lambda r, i, c: fmt(r.get('pytorch', {}).get('median_ms'), '.1f')),
    ('omni ms', 'omniloc ms', 8, lambda r, i, c: fmt(r.get('omniloc', {}).get('median_ms'), '.1f')),
    ('omni/ORT', 'omniloc / ORT', 8, lambda r, i, c: fmt(r['omniloc_over_ort'], '.2f')),
    ('omni/PT', 'omniloc / PyTorch', 7, lambda r, i, c: fmt(r['omniloc_over_pytorch'], '.2f')),
    ('%peak', 'omniloc % of peak', 5, lambda r, i, c: fmt(r['omniloc_peak_pct'], '.0f')),
    ('xORT', 'ORT speed-up', 5, lambda r, i, c: fmt(r['speedup'].get('ort'), '.2f')),
    ('xPT', 'PyTorch speed-up', 5, lambda r, i, c: fmt(r['speedup'].get('pytorch'), '.2f')),
    ('xomni', 'omniloc speed-up', 5, lambda r, i, c: fmt(r['speedup'].get('omniloc'), '.2f')),
    ('RSS ORT', 'ORT RSS MiB', 7, lambda r, i, c: fmt(r.get('ort', {}).get('peak_rss_mb'), '.0f')),
    ('RSS PT', 'PyTorch RSS MiB', 6, lambda r, i, c: fmt(r.get('pytorch', {}).get('peak_rss_mb'), '.0f')),
    ('RSS omni', 'omniloc RSS MiB', 8, lambda r, i, c: fmt(r.get('omniloc', {}).get('peak_rss_mb'), '.0f')),
    ('weights', 'weights MiB', 7, lambda r, i, c: fmt(i[r['arch']]['weights_mb'], '.0f')),
    ('|dORT|', 'max abs dlogit omniloc-ORT', 8, lambda r, i, c: fmt(c.get(r['arch'], {}).get('ort_vs_omniloc'), '.1e')),
    ('|dPT|', 'max abs dlogit omniloc-PyTorch', 8,
     lambda r, i, c: fmt(c.get(r['arch'], {}).get('pytorch_vs_omniloc'), '.1e')),
    ('|dORT-PT|', 'max abs dlogit ORT-PyTorch', 9,
     lambda r, i, c: fmt(c.get(r['arch'], {}).get('ort_vs_pytorch'), '.1e')),
]


def print_table(rows, info, checks, markdown):
    if markdown:
        print('| ' + ' | '.join(c[1] for c in COLUMNS) + ' |')
        print('|' + '---|' * len(COLUMNS))
        for r in rows:
            print('| ' + ' | '.join(c[3](r, info, checks) for c in COLUMNS) + ' |')
    else:
        print(' '.join(f'{c[0]:>{c[2]}}' if k else f'{c[0]:<{c[2]}}' for k, c in enumerate(COLUMNS)))
        for r in rows:
            print(' '.join(f'{c[3](r, info, checks):>{c[2]}}' if k else f'{c[3](r, info, checks):<{c[2]}}'
                           for k, c in enumerate(COLUMNS)))


def print_notes(meta, rows, checks, markdown):
    """What the run was (for the record in docs/performance.md) and anything skipped or failed."""
    b = '- ' if markdown else '# '
    print(f'{b}{meta["date"]}, commit {meta["commit"]}, {meta["cpu"]}, load average {meta["load_before"]} before / '
          f'{meta["load_after"]} after; {meta["shape"]}, {meta["warmup"]} warm-up + {meta["runs"]} timed run(s) '
          f'per peer (median)' + (f', {meta["rounds"]} alternating rounds (median of the rounds\' medians)'
                                  if meta.get("rounds", 1) > 1 else '') + '; '
          f'ORT {meta["ort_version"] or "-"}, PyTorch {meta["torch_version"] or "-"}, '
          f'omniloc kernels {meta["omniloc_isa"] or "-"} (binary built {meta["omniloc_built"]}); OMP_WAIT_POLICY={meta["omp_wait_policy"] or "unset"}')
    for peer, why in meta['skipped'].items():
        print(f'{b}{peer} skipped: {why}')
    for r in rows:
        for peer in PEERS:
            if 'error' in r.get(peer, {}):
                print(f'{b}{r["arch"]} threads={r["threads"]}: {peer} failed: {r[peer]["error"]}')
    for arch, c in checks.items():
        if 'error' in c:
            print(f'{b}{arch}: logits check failed: {c["error"]}')
        elif c.get('onnx_replaced'):
            print(f'{b}{arch}: exported with {"; ".join(c["onnx_replaced"])} as matrix products (torch.onnx 1.13 '
                  f'cannot export that adaptive pool; eager max |diff| {c["onnx_patch_max_abs_diff"]:.1e})')
    if checks:
        scale = ', '.join(f'{arch} {c["max_abs_logit"]:.2g}' for arch, c in checks.items() if 'max_abs_logit' in c)
        print(f'{b}logits check (dlogit columns: omniloc vs ORT, omniloc vs PyTorch, and ORT vs PyTorch for '
              f'scale): omniloc infer on the converted state_dict, the same input; largest |logit|: {scale}')


def main():
    if '--train' in sys.argv[1:]:  # the training-step comparison has its own script
        script = os.path.join(HERE, 'compare_train.py')
        os.execv(sys.executable, [sys.executable, script, *[s for s in sys.argv[1:] if s != '--train']])
    if len(sys.argv) > 1 and sys.argv[1] == '_export':
        return export_worker(sys.argv[2:])
    if len(sys.argv) > 1 and sys.argv[1] == '_time_pytorch':
        return pytorch_worker(sys.argv[2:])
    a = main_args(sys.argv[1:])
    if not os.access(a.omniloc, os.X_OK):
        raise SystemExit(f'compare: no omniloc binary at {a.omniloc} (build it, or pass --omniloc)')
    a.omniloc = os.path.abspath(a.omniloc)
    a.cache, a.ort_prefix = os.path.abspath(a.cache), os.path.abspath(a.ort_prefix)
    load_before = load_average()

    peers, skipped = [], {}
    torch_problem = probe_pytorch()
    if torch_problem:
        skipped['torch-missing'] = torch_problem
    ort_version = None
    for peer in a.peers:
        if peer == 'pytorch' and torch_problem:
            skipped['pytorch'] = f'torch/torchvision do not import ({torch_problem})'
            continue
        if peer == 'ort':
            ort_version, why = ensure_ort(a.ort_prefix)
            if why:
                skipped['ort'] = why
                continue
        peers.append(peer)
    for peer, why in skipped.items():
        if peer != 'torch-missing':
            log(f'{peer} skipped: {why}')

    rows, checks, info, bad_archs = measure(a, peers, skipped)
    derive(rows, info)
    skipped.pop('torch-missing', None)
    isa = next((r['omniloc'].get('isa') for r in rows if 'isa' in r.get('omniloc', {})), None)
    torch_version = next((r['pytorch'].get('torch') for r in rows if 'torch' in r.get('pytorch', {})), None)
    meta = {'date': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'commit': git_commit(), 'cpu': cpu_model(), 'nproc': os.cpu_count(),
            'load_before': load_before, 'load_after': load_average(),
            'shape': f'{a.batch}x3x{a.height}x{a.width}', 'warmup': a.warmup, 'runs': a.runs, 'rounds': a.rounds, 'seed': a.seed,
            'peers': peers, 'skipped': skipped, 'ort_version': ort_version, 'torch_version': torch_version,
            'omniloc_isa': isa, 'omniloc_binary': a.omniloc,
            'omniloc_built': datetime.datetime.fromtimestamp(os.path.getmtime(a.omniloc), datetime.timezone.utc)
            .strftime('%Y-%m-%d %H:%M UTC'), 'omp_wait_policy': os.environ.get('OMP_WAIT_POLICY'),
            'peak_gflops_per_core': PEAK_GFLOPS_PER_CORE}
    print_notes(meta, rows, checks, a.markdown)
    if a.markdown:
        print()
    print_table(rows, info, checks, a.markdown)
    if a.json:
        with open(a.json, 'w') as f:
            json.dump({'meta': meta, 'backbones': info, 'checks': checks, 'rows': rows}, f, indent=1)
    for arch, why in bad_archs.items():
        print(f'{"- " if a.markdown else "# "}{arch} skipped: {why}')
    failed = bad_archs or any('error' in r.get(p, {}) for r in rows for p in PEERS)
    return 1 if failed or not peers else 0


if __name__ == '__main__':
    sys.exit(main())
