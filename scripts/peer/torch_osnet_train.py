"""Peer for `rpf bench trainer`: one OCL training step in PyTorch eager, fp32.

torchreid 0.2.5's own OSNet x0_25 (loaded by path from the sdist that
`rpf bench reid`/`rpf bench trainer` download into ~/.cache/rpf/peer, never
copied into this repository); conv1 and conv2 frozen in eval mode, conv3 on
trainable; batch 64 (32 target, 32 other) at 256×128; the same loss as rpf's
trainer: 2-class CE (label smoothing 0.1) on the global feature and on the
concatenated part features, plus the part-averaged batch-hard triplet loss;
SGD lr 0.01. Prints one JSON object: median seconds per step.

`--device cuda` runs the same step on a GPU (timed with the device
synchronised), for `scripts/gpu/trainer_step.sh`: rpf's own trainer links
libtorch 2.15 through tch and cannot run on a machine whose PyTorch is another
version, so this peer is what such a machine can measure of the step.
"""
import argparse, importlib.util, json, statistics, time

import torch
import torch.nn.functional as F

p = argparse.ArgumentParser()
p.add_argument("--osnet", required=True)
p.add_argument("--threads", type=int, default=2)
p.add_argument("--repeats", type=int, default=10)
p.add_argument("--batch", type=int, default=64)
p.add_argument("--device", default="cpu")
a = p.parse_args()
dev = torch.device(a.device)
torch.set_num_threads(a.threads)
torch.manual_seed(0)

spec = importlib.util.spec_from_file_location("osnet", a.osnet)
osnet = importlib.util.module_from_spec(spec)
spec.loader.exec_module(osnet)
model = osnet.osnet_x0_25(num_classes=751, pretrained=False)
model.to(dev).train()
frozen = [model.conv1, model.maxpool, model.conv2]
for m in frozen:
    m.eval()
    for q in m.parameters():
        q.requires_grad_(False)
head_g = torch.nn.Linear(512, 2).to(dev)
head_c = torch.nn.Linear(5 * 128, 2).to(dev)
params = [q for q in model.parameters() if q.requires_grad] + list(head_g.parameters()) + list(head_c.parameters())
opt = torch.optim.SGD(params, lr=0.01)

b = a.batch
x = torch.randn(b, 3, 256, 128, device=dev)
labels = torch.tensor([1] * (b // 2) + [0] * (b - b // 2), device=dev)
# Part rows of the 16-row feature map: head, torso, legs, feet, whole.
rows = [(0, 3), (2, 9), (8, 15), (13, 16), (0, 16)]


def step():
    f = model.featuremaps(x)  # frozen stages run in eval mode without gradients
    g = model.fc(model.global_avgpool(f).flatten(1))
    parts = torch.stack([f[:, :, r0:r1].mean((2, 3)) for r0, r1 in rows], 1)
    parts = F.normalize(parts, dim=2)
    loss = F.cross_entropy(head_g(g), labels, label_smoothing=0.1)
    loss = loss + F.cross_entropy(head_c(parts.flatten(1)), labels, label_smoothing=0.1)
    d = torch.cdist(parts.transpose(0, 1), parts.transpose(0, 1)).mean(0)
    t = labels.bool()
    pos = d[t][:, t].max(1).values
    neg = d[t][:, ~t].min(1).values
    loss = loss + F.relu(pos - neg + 1.0).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()


def sync():
    if dev.type == "cuda":
        torch.cuda.synchronize()


step()
sync()
times = []
for _ in range(a.repeats):
    t0 = time.perf_counter()
    step()
    sync()
    times.append(time.perf_counter() - t0)
print(json.dumps({"step_s": statistics.median(times), "device": str(dev), "batch": b, "torch": torch.__version__}))
