"""PyTorch oracle for the training loop (tests/localization/test_training_parity.cpp).

usage: ref_training.py OUTDIR ARCH:BATCH:HxW [ARCH:BATCH:HxW...]

Per architecture: a torchvision model with 4 classes and its random init (dropout set to p=0, because the two
libraries' random streams differ and the test compares the loss trajectories, not the masks), a fixed set of
64 random images at 3xHxW with random labels, a batch order of 20 steps of BATCH (shuffled epochs, as the
trainer draws them), and the 20 losses of torch.optim.SGD(lr=1e-3, momentum=0.9), the paper's settings, in
train mode. With 64 images the loss stays of order 1 over the 20 steps (8 images let ResNet-18 memorise them
and drive the loss to 1e-3, where a relative comparison measures only rounding chaos).

The trajectory is run twice, in float64 (the oracle: the saved losses) and in float32 from the same float32
init and data. If the two differ by more than F32_BOUND relative at any step the setup is chaotic (rounding
is amplified step by step, so no float32 engine can be held to the test's 1e-3) and the oracle refuses it.
"""
import copy
import os
import sys

import torch
import torchvision

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import oracle_io  # noqa: E402

torch.set_num_threads(2)

STEPS = 20
IMAGES = 64
F32_BOUND = 2e-4  # a fifth of the test's 1e-3


def trajectory(model, x, y, order):
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    losses = []
    for step in range(STEPS):
        idx = order[step]
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(x[idx]), y[idx])
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def main():
    out = sys.argv[1]
    for spec in sys.argv[2:]:
        arch, batch, hw = spec.split(':')
        batch = int(batch)
        h, w = (int(v) for v in hw.split('x'))
        torch.manual_seed(7)
        # ResNets with torchvision's zero_init_residual=True (the BN closing each residual branch starts at gamma
        # 0, so each block starts as identity): with the default init the ResNet-18 setup is chaotic, PyTorch
        # float32 vs float64 losses 1.4e-4 apart at step 4, 1.9e-3 at step 6, 3e-2 at step 18 (batch 16: 4e-3
        # by step 12; ResNet-34: 1.6e-2 by step 4). With it they stay within 2.5e-5 over the 20 steps, and
        # every parameter is still trained: the gammas get gradients at step 0, the branch weights from step 1.
        kwargs = {'zero_init_residual': True} if arch.startswith(('resnet', 'resnext', 'wide_resnet')) else {}
        model = getattr(torchvision.models, arch)(num_classes=4, **kwargs)
        for m in model.modules():
            if isinstance(m, torch.nn.Dropout):
                m.p = 0.0
        g = torch.Generator().manual_seed(11)
        x = torch.rand((IMAGES, 3, h, w), generator=g)
        y = torch.randint(0, 4, (IMAGES,), generator=g)
        epochs = -(-STEPS * batch // IMAGES)
        order = torch.cat([torch.randperm(IMAGES, generator=g) for _ in range(epochs)])[:STEPS * batch]
        order = order.reshape(STEPS, batch)
        init = {k: v.clone() for k, v in model.state_dict().items()}
        losses64 = trajectory(copy.deepcopy(model).double(), x.double(), y, order)
        losses32 = trajectory(model, x, y, order)
        worst = max(abs(a - b) / abs(b) for a, b in zip(losses32, losses64))
        print('%s: float32 vs float64 PyTorch losses, worst step %.3g relative' % (spec, worst))
        if worst > F32_BOUND:
            raise SystemExit('%s: chaotic setup, float32 PyTorch losses %.3g (relative) off float64 (bound %g): '
                             'float32 vs float64 per step: %s' % (spec, worst, F32_BOUND, list(zip(losses32, losses64))))
        oracle_io.save(os.path.join(out, arch + '_init.safetensors'), init)
        oracle_io.save(os.path.join(out, arch + '_data.safetensors'),
                       {'x': x, 'y': y, 'order': order.to(torch.int64),
                        'losses': torch.tensor(losses64, dtype=torch.float64)})


if __name__ == '__main__':
    main()
