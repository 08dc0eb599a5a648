"""Checkpoints for tests/weights_converter: torchvision models with seeded random weights, saved the four ways
omniloc convert reads, plus hand-made malformed files. One python run writes everything (torch start-up is slow).

  ref_checkpoints.py OUTDIR ARCH[,ARCH...] [--imagenet ARCH] [--reference ARCH]

For each ARCH (9 classes, seed 0): ARCH.zip.pth (torch.save(state_dict)), ARCH.legacy.pth
(_use_new_zipfile_serialization=False), ARCH.whole.pth (torch.save(model)), ARCH.safetensors, and ARCH.keys.txt
(the state_dict's names and shapes). --imagenet ARCH adds ARCH.imagenet.pth, a 1000-class state_dict.
--reference ARCH adds ARCH.ref.safetensors with the input, logits and descriptor of the 9-class model on one
1x3x64x96 image (eval mode, after calibrating and perturbing BN statistics so the numbers stay O(1)).
Malformed files (bad_*.pth) are described in the test that reads them.
"""
import collections
import io
import json
import os
import pickle
import struct
import sys
import zipfile

import numpy as np
import torch
import torchvision

import oracle_io

_ST = {torch.float32: 'F32', torch.float64: 'F64', torch.float16: 'F16', torch.bfloat16: 'BF16',
       torch.int64: 'I64', torch.int32: 'I32', torch.uint8: 'U8'}


def save_safetensors(path, tensors):
    """Like oracle_io.save but keeps 0-d shapes (num_batches_tracked is int64 [])."""
    header, blobs, off = {}, [], 0
    for name, t in tensors.items():
        t = t.detach().contiguous()
        b = t.view(torch.uint8).numpy().tobytes() if t.dtype == torch.bfloat16 else t.numpy().tobytes()
        header[name] = {'dtype': _ST[t.dtype], 'shape': list(t.shape), 'data_offsets': [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b' ' * ((8 - len(h) % 8) % 8)
    with open(path, 'wb') as f:
        f.write(struct.pack('<Q', len(h)) + h + b''.join(blobs))


def build(arch, classes, seed):
    torch.manual_seed(seed)
    return torchvision.models.__dict__[arch](num_classes=classes).eval()


def write_formats(out, arch):
    m = build(arch, 9, 0)
    sd = m.state_dict()
    torch.save(sd, os.path.join(out, arch + '.zip.pth'))
    torch.save(sd, os.path.join(out, arch + '.legacy.pth'), _use_new_zipfile_serialization=False)
    torch.save(m, os.path.join(out, arch + '.whole.pth'))
    save_safetensors(os.path.join(out, arch + '.safetensors'), sd)
    with open(os.path.join(out, arch + '.keys.txt'), 'w') as f:
        for k, v in sd.items():
            f.write('%s %s\n' % (k, list(v.shape)))


def write_reference(out, arch):
    m = build(arch, 9, 0)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        # Calibrate BN running statistics with one training-mode pass, then perturb them and every affine /
        # bias / layer-scale so that folding or ordering mistakes show.
        m.train()
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.momentum = 1.0
        m(torch.rand(2, 3, 64, 96, generator=g))
        m.eval()
        for name, t in m.state_dict().items():
            if t.dtype.is_floating_point and ('running' in name or name.endswith('bias') or 'layer_scale' in name):
                t.mul_(1 + 0.1 * torch.rand(t.shape, generator=g)).add_(0.01 * torch.rand(t.shape, generator=g))
        torch.save(m.state_dict(), os.path.join(out, arch + '.calibrated.pth'))
        x = torch.rand(1, 3, 64, 96, generator=g)
        logits = m(x)
    oracle_io.save(os.path.join(out, arch + '.ref.safetensors'), {'input': x, 'logits': logits})


class FakeStorage:
    def __init__(self, key, numel, kind='FloatStorage'):
        self.key, self.numel, self.kind = key, numel, kind


class FakeTensor:
    """Pickles as _rebuild_tensor_v2(storage, offset, size, stride, False, OrderedDict())."""

    def __init__(self, storage, offset, size, stride):
        self.args = (storage, offset, tuple(size), tuple(stride), False, collections.OrderedDict())

    def __reduce__(self):
        return (torch._utils._rebuild_tensor_v2, self.args)


class TorchLikePickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, FakeStorage):
            return ('storage', getattr(torch, obj.kind), obj.key, 'cpu', obj.numel)
        return None


def write_zip(path, obj, storages, prefix='archive'):
    buf = io.BytesIO()
    TorchLikePickler(buf, protocol=2).dump(obj)
    with zipfile.ZipFile(path, 'w', zipfile.ZIP_STORED) as z:
        z.writestr(prefix + '/data.pkl', buf.getvalue())
        for key, data in storages.items():
            z.writestr(prefix + '/data/' + key, data)
        z.writestr(prefix + '/version', b'3\n')


class Evil:
    def __init__(self, fn, arg):
        self.fn, self.arg = fn, arg

    def __reduce__(self):
        return (self.fn, (self.arg,))


def write_malformed(out):
    floats = np.arange(4, dtype=np.float32).tobytes()
    ok = FakeStorage('0', 4)
    # A valid hand-made checkpoint, the base the C++ test corrupts further (and a strided view to materialise).
    write_zip(os.path.join(out, 'handmade_ok.pth'),
              collections.OrderedDict([('w', FakeTensor(ok, 0, (2, 2), (1, 2))), ('v', FakeTensor(ok, 1, (3,), (1,)))]),
              {'0': floats}, prefix='some_stem')
    write_zip(os.path.join(out, 'bad_os_system.pth'), {'w': Evil(os.system, 'echo pwned')}, {})
    write_zip(os.path.join(out, 'bad_eval.pth'), {'w': Evil(eval, '1+1')}, {})
    # The tensor needs 6 elements, the storage declares (and holds) 4.
    write_zip(os.path.join(out, 'bad_short_storage.pth'), {'w': FakeTensor(ok, 0, (2, 3), (3, 1))}, {'0': floats})
    # The storage entry holds fewer bytes than its declared numel.
    write_zip(os.path.join(out, 'bad_short_entry.pth'), {'w': FakeTensor(FakeStorage('0', 8), 0, (8,), (1,))},
              {'0': floats})
    # A shape whose byte size overflows int64.
    write_zip(os.path.join(out, 'bad_overflow.pth'),
              {'w': FakeTensor(ok, 0, (2 ** 62, 2 ** 62), (2 ** 62, 1))}, {'0': floats})
    # A whole model that names a non-module global.
    write_zip(os.path.join(out, 'bad_builtins_exec.pth'), Evil(exec, 'import os'), {})


def main():
    out, archs = sys.argv[1], [a for a in sys.argv[2].split(',') if a]
    torch.set_num_threads(2)
    for a in archs:
        write_formats(out, a)
    args = sys.argv[3:]
    for flag, value in zip(args[::2], args[1::2]):
        if flag == '--imagenet':
            torch.save(build(value, 1000, 3).state_dict(), os.path.join(out, value + '.imagenet.pth'))
        elif flag == '--reference':
            write_reference(out, value)
        else:
            raise SystemExit('unknown flag ' + flag)
    write_malformed(out)


if __name__ == '__main__':
    main()
