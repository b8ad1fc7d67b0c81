#!/usr/bin/env python3
"""BlazePose full on a batch of persons in one ONNX Runtime call, against one call per
person (README, "Batched BlazePose"): whether perception's per-person keypoint cost
on PETS09 (six to eight people a frame) falls when the persons go through together.

The shared model's batch dimension is fixed at 1; its three Reshapes already use -1,
so the batch is made symbolic and nothing else changes. Outputs are compared, then
8 persons are timed both ways (medians of --repeats) at 1 and 2 intra-op threads.
Random inputs: the cost of these convolutions does not depend on the pixels.

Needs `onnx` besides onnxruntime and numpy, which the project venv does not install:
    python3 -m venv /tmp/qv && /tmp/qv/bin/pip install onnxruntime==1.31.1 onnx numpy
    /tmp/qv/bin/python scripts/analysis/blazepose_batch.py [--shared ../shared]
"""
import argparse, os, tempfile, time
import numpy as np, onnx, onnxruntime as ort

ap = argparse.ArgumentParser()
ap.add_argument("--shared", default="../shared")
ap.add_argument("--persons", type=int, default=8)
ap.add_argument("--repeats", type=int, default=7)
a = ap.parse_args()

model = os.path.join(a.shared, "models", "blazepose_landmark_full_world.onnx")
m = onnx.load(model)
for v in list(m.graph.input) + list(m.graph.output):
    v.type.tensor_type.shape.dim[0].dim_param = "N"
batched = os.path.join(tempfile.mkdtemp(), "blazepose_batched.onnx")
onnx.save(m, batched)

def session(path, threads):
    o = ort.SessionOptions()
    o.intra_op_num_threads, o.inter_op_num_threads, o.log_severity_level = threads, 1, 3
    return ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])

x = np.random.default_rng(0).random((a.persons, 256, 256, 3), dtype=np.float32)
for threads in (2, 1):
    one, many = session(model, threads), session(batched, threads)
    name = one.get_inputs()[0].name
    each = np.concatenate([one.run(None, {name: x[i : i + 1]})[0] for i in range(a.persons)])
    together = many.run(None, {name: x})[0]
    single, batch = [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        for i in range(a.persons):
            one.run(None, {name: x[i : i + 1]})
        single.append(time.perf_counter() - t)
        t = time.perf_counter()
        many.run(None, {name: x})
        batch.append(time.perf_counter() - t)
    s, b = 1e3 * np.median(single), 1e3 * np.median(batch)
    print(f"{threads} threads: {a.persons} persons one by one {s:.1f} ms, in one batch {b:.1f} ms "
          f"(batch / one by one {b / s:.2f}); largest output difference {np.abs(each - together).max():.2g}")
