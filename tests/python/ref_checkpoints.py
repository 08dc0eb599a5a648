"""Checkpoints for tests/weights_converter: torchvision models with seeded random weights, saved the four ways
omniloc convert reads, plus hand-made malformed files. One python run writes everything (torch start-up is slow).

  ref_checkpoints.py OUTDIR ARCH[,ARCH...] [--imagenet ARCH] [--reference ARCH]
  ref_checkpoints.py OUTDIR --paper ARCH[,ARCH...] --omniloc BIN

For each ARCH (9 classes, seed 0): ARCH.zip.pth (torch.save(state_dict)), ARCH.legacy.pth
(_use_new_zipfile_serialization=False), ARCH.whole.pth (torch.save(model)), ARCH.safetensors, and ARCH.keys.txt
(the state_dict's names and shapes). --imagenet ARCH adds ARCH.imagenet.pth, a 1000-class state_dict.
--reference ARCH adds ARCH.ref.safetensors with the input, logits and descriptor of the 9-class model on one
1x3x64x96 image (eval mode, after calibrating and perturbing BN statistics so the numbers stay O(1)).
Malformed files (bad_*.pth) are described in the test that reads them.

--paper (the paper's six, up to 790 MB per file, so never four files of one model on disk at once): per ARCH,
the well-conditioned random weights of ref_models2.randomise (calibrated at 128x512; num_batches_tracked
random above 2^24), the float64 PyTorch reference on one 1x3x128x512 input (paper_ARCH.ref.safetensors: input,
logits, descriptor; paper_ARCH.input.npy), then the four formats one after another: each is written, converted
with `BIN convert`, and deleted, the converted output's SHA-256 recorded and the output deleted, except the
zip one, which is compared with the state_dict tensor by tensor, run by `BIN infer --logits
paper_ARCH.logits.npy --descriptor paper_ARCH.descriptor.npy`, and then deleted. paper_manifest.json: per ARCH
and format, the convert exit code, its output, the checkpoint's size and the output's SHA-256; per ARCH the
model's tensor names in file order, the names differing from the state_dict, and the infer exit code and output.
The test asserts on all of it.
"""
import collections
import hashlib
import io
import json
import os
import pickle
import struct
import subprocess
import sys
import time
import zipfile

import numpy as np
import torch
import torchvision

import oracle_io
import ref_models2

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


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 24), b''):
            h.update(block)
    return h.hexdigest()


PAPER_FORMATS = ('zip.pth', 'legacy.pth', 'whole.pth', 'safetensors')


def differing_tensors(model_path, sd):
    """The names in a safetensors file in file order, those whose dtype, shape or bytes differ from the
    state_dict's (read through a memory map: the file may be 790 MB), and its __metadata__."""
    with open(model_path, 'rb') as f:
        n = struct.unpack('<Q', f.read(8))[0]
        header = json.loads(f.read(n))
    metadata = header.pop('__metadata__', {})
    data = np.memmap(model_path, dtype=np.uint8, mode='r', offset=8 + n)
    names, differ = list(header), []
    for name, info in header.items():
        t = sd.get(name)
        s, e = info['data_offsets']
        if (t is None or info['dtype'] != _ST.get(t.dtype) or info['shape'] != list(t.shape) or
                data[s:e].tobytes() != t.contiguous().numpy().tobytes()):
            differ.append(name)
    differ += [k for k in sd if k not in header]
    del data
    return names, differ, metadata


def write_paper(out, archs, omniloc):
    """Per ARCH: weights, float64 reference, then each format written, converted and deleted in turn; the
    zip-converted model is checked against the state_dict, run by `omniloc infer`, and deleted. At most three
    files of one model exist at a time (the kept model, a checkpoint, its conversion)."""
    manifest = {}
    for i, arch in enumerate(archs):
        started = time.time()
        gen = torch.Generator().manual_seed(100 + i)
        m = build(arch, 9, 100 + i)
        ref_models2.randomise(m, gen, (128, 512))
        # Training-sized counters, above float32's 2^24 integer range: they must come through exactly.
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.num_batches_tracked.fill_(int(torch.randint(1 << 24, 1 << 40, (1,), generator=gen)))
        x = torch.rand(1, 3, 128, 512, generator=gen)
        m64 = ref_models2.float64_copy(m)
        logits, descriptor = ref_models2.reference_outputs(m, m64, x, arch + ' 128x512')
        del m64
        print('%s: reference %.0f s' % (arch, time.time() - started))
        tag = os.path.join(out, 'paper_' + arch)
        oracle_io.save(tag + '.ref.safetensors', {'input': x, 'logits': logits, 'descriptor': descriptor})
        np.save(tag + '.input.npy', x.numpy())
        sd = m.state_dict()
        entry = {}
        model = tag + '.omniloc.safetensors'
        for fmt in PAPER_FORMATS:
            ck = tag + '.' + fmt
            if fmt == 'zip.pth':
                torch.save(sd, ck)
            elif fmt == 'legacy.pth':
                torch.save(sd, ck, _use_new_zipfile_serialization=False)
            elif fmt == 'whole.pth':
                torch.save(m, ck)
            else:
                save_safetensors(ck, sd)
            converted = model if fmt == 'zip.pth' else ck + '.omniloc.safetensors'
            run = subprocess.run([omniloc, 'convert', '--arch', arch, '--in', ck, '--out', converted],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            entry[fmt] = {'exit_code': run.returncode, 'log': run.stdout, 'checkpoint_bytes': os.path.getsize(ck),
                          'sha256': sha256_of(converted) if os.path.exists(converted) else ''}
            os.remove(ck)
            if fmt != 'zip.pth' and os.path.exists(converted):
                os.remove(converted)
            print('%s %s: written and converted, %.0f s' % (arch, fmt, time.time() - started))
        if os.path.exists(model):
            entry['model_bytes'] = os.path.getsize(model)
            names, differ, metadata = differing_tensors(model, sd)
            entry.update(model_tensors=names, differing_tensors=differ, model_metadata=metadata)
            run = subprocess.run([omniloc, 'infer', '--model', model, '--input', tag + '.input.npy', '--logits',
                                  tag + '.logits.npy', '--descriptor', tag + '.descriptor.npy', '--json'],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            entry['infer'] = {'exit_code': run.returncode, 'log': run.stdout}
            os.remove(model)
        manifest[arch] = entry
        del m, sd
        print('%s: %.0f s (%d MB per checkpoint)' % (arch, time.time() - started,
                                                    entry['zip.pth']['checkpoint_bytes'] >> 20))
    with open(os.path.join(out, 'paper_manifest.json'), 'w') as f:
        json.dump(manifest, f, indent=1)


def main():
    out = sys.argv[1]
    torch.set_num_threads(2)
    if sys.argv[2] == '--paper':
        if len(sys.argv) != 6 or sys.argv[4] != '--omniloc':
            raise SystemExit('usage: ref_checkpoints.py OUTDIR --paper ARCH[,ARCH...] --omniloc BIN')
        write_paper(out, [a for a in sys.argv[3].split(',') if a], sys.argv[5])
        return
    archs = [a for a in sys.argv[2].split(',') if a]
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
