"""Shared I/O for the PyTorch oracle scripts: safetensors written by hand (no extra package needed).

save(path, {name: tensor_or_array}, metadata) writes the standard format: 8-byte little-endian header length,
JSON header, raw little-endian data. load(path) reads it back as numpy arrays.
"""
import json
import struct

import numpy as np

_DTYPES = {np.dtype('float32'): 'F32', np.dtype('float64'): 'F64', np.dtype('float16'): 'F16',
           np.dtype('int64'): 'I64', np.dtype('int32'): 'I32', np.dtype('uint8'): 'U8'}
_NP = {v: k for k, v in _DTYPES.items()}


def _to_numpy(v):
    if hasattr(v, 'detach'):
        v = v.detach().cpu().contiguous().numpy()
    # np.ascontiguousarray would turn a 0-d array (a BatchNorm's num_batches_tracked) into shape [1].
    return np.array(v, order='C', copy=True)


def save(path, tensors, metadata=None):
    header = {}
    if metadata:
        header['__metadata__'] = {str(k): str(v) for k, v in metadata.items()}
    blobs = []
    offset = 0
    for name, v in tensors.items():
        a = _to_numpy(v)
        b = a.tobytes()
        header[name] = {'dtype': _DTYPES[a.dtype], 'shape': list(a.shape), 'data_offsets': [offset, offset + len(b)]}
        blobs.append(b)
        offset += len(b)
    h = json.dumps(header, separators=(',', ':')).encode()
    h += b' ' * ((8 - len(h) % 8) % 8)
    with open(path, 'wb') as f:
        f.write(struct.pack('<Q', len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def load(path):
    with open(path, 'rb') as f:
        data = f.read()
    n = struct.unpack('<Q', data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = header.pop('__metadata__', {})
    base = 8 + n
    out = {}
    for name, info in header.items():
        s, e = info['data_offsets']
        out[name] = np.frombuffer(data[base + s:base + e], dtype=_NP[info['dtype']]).reshape(info['shape']).copy()
    return out, meta
