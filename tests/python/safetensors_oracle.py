"""Oracle for tests/engine/test_safetensors.cpp (numpy only, no torch start-up cost).

  safetensors_oracle.py write OUT.safetensors   known values in every dtype oracle_io writes, plus metadata
  safetensors_oracle.py check IN.safetensors    reads a file omniloc wrote and prints each tensor's values
  safetensors_oracle.py halves OUT.safetensors  all 65536 binary16 patterns, their float32 values (numpy's),
                                                and float32 probes with numpy's float16 rounding of them
"""
import sys

import numpy as np

import oracle_io


def write(path):
    tensors = {
        'f32': np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5 - 1.0,
        'f64': np.array([1.0 / 3.0, -2.5, 1e300], dtype=np.float64),
        'f16': np.array([0.1, -65504.0, 6e-8, np.inf], dtype=np.float16),
        'i64': np.array([-(2 ** 40), 7], dtype=np.int64),
        'i32': np.array([[-3], [2 ** 30]], dtype=np.int32),
        'u8': np.array([0, 255, 17], dtype=np.uint8),
        'scalar': np.array(42, dtype=np.int64),
        'empty': np.zeros((0, 4), dtype=np.float32),
    }
    oracle_io.save(path, tensors, {'source': 'oracle', 'n': '8'})


def check(path):
    tensors, meta = oracle_io.load(path)
    for k in sorted(meta):
        print('meta', k, meta[k])
    for name in sorted(tensors):
        a = tensors[name]
        print(name, a.dtype, list(a.shape), ' '.join(repr(float(x)) for x in a.reshape(-1)))


def halves(path):
    bits = np.arange(65536, dtype=np.uint32).astype(np.uint16)
    values = bits.view(np.float16).astype(np.float32)
    rng = np.random.default_rng(5)
    probes = np.concatenate([
        rng.standard_normal(20000).astype(np.float32) * np.float32(10.0) ** rng.integers(-9, 6, 20000).astype(np.float32),
        np.array([65504, 65519.99, 65520, 65536, 1e-8, 2.98e-8, 2.99e-8, 6.1e-5, -0.0, np.inf, -np.inf],
                 dtype=np.float32),
        # exact ties between adjacent halves, to check round-half-to-even
        (np.arange(1, 2048, dtype=np.float32) + np.float32(0.5)) * np.float32(2.0 ** -10),
    ]).astype(np.float32)
    rounded = probes.astype(np.float16).view(np.uint16).astype(np.int32)
    oracle_io.save(path, {'bits': bits.astype(np.int32), 'values': values, 'probes': probes,
                          'rounded': rounded})


if __name__ == '__main__':
    {'write': write, 'check': check, 'halves': halves}[sys.argv[1]](sys.argv[2])
