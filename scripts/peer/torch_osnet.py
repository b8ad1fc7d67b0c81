"""Peer for `rpf bench reid`: OSNet x0_25 feature maps in PyTorch eager, fp32.

The network definition is torchreid 0.2.5's own `osnet.py`, loaded by path from
the sdist that `rpf bench reid` downloads into ~/.cache/rpf/peer (never copied
into this repository). Prints one JSON object: median ms per batch size.
"""
import argparse, importlib.util, json, statistics, time

import torch

p = argparse.ArgumentParser()
p.add_argument("--osnet", required=True, help="path to torchreid/reid/models/osnet.py")
p.add_argument("--threads", type=int, default=2)
p.add_argument("--batches", default="1,4,8")
p.add_argument("--repeats", type=int, default=20)
a = p.parse_args()

torch.set_num_threads(a.threads)
spec = importlib.util.spec_from_file_location("osnet", a.osnet)
osnet = importlib.util.module_from_spec(spec)
spec.loader.exec_module(osnet)
model = osnet.osnet_x0_25(num_classes=751, pretrained=False).eval()
out = {}
with torch.no_grad():
    for b in [int(x) for x in a.batches.split(",")]:
        x = torch.randn(b, 3, 256, 128)
        model.featuremaps(x)
        times = []
        for _ in range(a.repeats):
            t = time.perf_counter()
            model.featuremaps(x)
            times.append((time.perf_counter() - t) * 1e3)
        out[f"b{b}"] = statistics.median(times)
print(json.dumps(out))
