"""Oracle for imaging/resize: F.interpolate(mode='bilinear', align_corners=False, antialias=False).

usage: imaging_resize_oracle.py IN.safetensors OUT.safetensors
IN holds uint8 images `img<i>` shaped [H, W, C] and int64 `size<i>` = [out_h, out_w]; OUT holds float32
`out<i>` shaped [out_h, out_w, C] (unrounded, so the C++ side states its own rounding tolerance).
"""
import sys

import torch
import torch.nn.functional as F

from oracle_io import load, save


def main():
    tensors, _ = load(sys.argv[1])
    out = {}
    i = 0
    while f'img{i}' in tensors:
        img = torch.from_numpy(tensors[f'img{i}']).float().permute(2, 0, 1).unsqueeze(0)
        h, w = (int(v) for v in tensors[f'size{i}'])
        y = F.interpolate(img, size=(h, w), mode='bilinear', align_corners=False, antialias=False)
        out[f'out{i}'] = y[0].permute(1, 2, 0).contiguous()
        i += 1
    save(sys.argv[2], out)


if __name__ == '__main__':
    main()
