#!/usr/bin/env python3
"""INT8 YOLOX-nano with ONNX Runtime's static quantization, against fp32 (README,
"INT8 YOLOX"): ms per frame and the person-score error, on 30 PETS09 frames.

Needs `onnx` besides onnxruntime and numpy, which the project venv does not install:
    python3 -m venv /tmp/qv && /tmp/qv/bin/pip install onnxruntime==1.31.1 onnx numpy
    /tmp/qv/bin/python scripts/analysis/int8_yolox.py [--shared ../shared] [--calibrate-on pets09]
Calibration uses 40 demo frames (every 8th); with --calibrate-on pets09 it uses the
evaluation frames themselves, to show the error is not a calibration-domain effect.
Needs ffmpeg. The letterbox here is nearest-neighbour (the same for both models).
"""
import argparse, os, subprocess, time, tempfile
import numpy as np, onnx, onnxruntime as ort
from onnx import version_converter
from onnxruntime.quantization import quantize_static, CalibrationDataReader, QuantFormat, QuantType, CalibrationMethod
from onnxruntime.quantization.shape_inference import quant_pre_process

ap = argparse.ArgumentParser()
ap.add_argument("--shared", default="../shared")
ap.add_argument("--calibrate-on", choices=["demo", "pets09"], default="demo")
ap.add_argument("--quantize-first-conv", action="store_true", help="quantize the first conv too (only the head stays fp32)")
ap.add_argument("--fp32-convs", type=int, default=1,
                help="keep the first N convs in fp32 (default 1; 0 = --quantize-first-conv). The activations after the "
                     "first conv span -0.3..100 with a median |x| of 0.26 (the input is 0-255), below one u8 step")
ap.add_argument("--convs-only", action="store_true", help="quantize the convolutions only (no Sigmoid/Mul/Add/Concat in int8)")
ap.add_argument("--only-conv", type=int, metavar="K",
                help="quantize the K-th convolution alone (0-based, in graph order; 1 is the one after the first SiLU)")
ap.add_argument("--stats", action="store_true", help="print the range of the first convolution's SiLU output on the first PETS09 frame")
a = ap.parse_args()
tmp = tempfile.mkdtemp()

def frames(path, w, h, n, step):
    raw = subprocess.run(["ffmpeg", "-loglevel", "error", "-i", path, "-vf", f"select=not(mod(n\\,{step}))", "-vsync", "0",
                          "-frames:v", str(n), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w, 3)

def letterbox(img, S=416):
    h, w, _ = img.shape; r = min(S / h, S / w); nh, nw = int(h * r), int(w * r)
    ys = (np.arange(nh) / r).astype(int).clip(0, h - 1); xs = (np.arange(nw) / r).astype(int).clip(0, w - 1)
    out = np.full((S, S, 3), 114, np.float32); out[:nh, :nw] = img[ys][:, xs][:, :, ::-1]
    return out.transpose(2, 0, 1)[None].copy()

demo = frames(os.path.join(a.shared, "data/demo/zed_following.mp4"), 640, 360, 40, 8)
pets = frames(os.path.join(a.shared, "data/pets09_s2l1/pets09_s2l1.mp4"), 768, 576, 30, 25)
calib = demo if a.calibrate_on == "demo" else pets

m = version_converter.convert_version(onnx.load(os.path.join(a.shared, "models/yolox_nano_416x416.onnx")), 17)
fp32 = os.path.join(tmp, "op17.onnx"); onnx.save(m, fp32)
pre = os.path.join(tmp, "pre.onnx"); quant_pre_process(fp32, pre, skip_symbolic_shape=True)
g = onnx.load(pre).graph; prod = {o: n for n in g.node for o in n.output}
# Kept in fp32: the first conv (unless --quantize-first-conv), and the head (each scale's concat of box, sigmoid(obj), sigmoid(cls),
# what feeds it, and the final reshapes/concat/transpose).
excl = {n.name for n in [n for n in g.node if n.op_type == "Conv"][:0 if a.quantize_first_conv else a.fp32_convs]}
for n in g.node:
    feeds = [prod.get(i) for i in n.input]
    if n.op_type == "Concat" and any(p is not None and p.op_type == "Sigmoid" and prod[p.input[0]].op_type == "Conv"
                                     and not any(x.op_type == "Mul" and p.output[0] in x.input for x in g.node) for p in feeds):
        excl.add(n.name)
        for p in filter(None, feeds):
            excl.add(p.name)
            if p.op_type == "Sigmoid":
                excl.add(prod[p.input[0]].name)
excl |= {n.name for n in [n for n in g.node if n.op_type in ("Concat", "Reshape", "Transpose")][-12:]}

convs = [n for n in g.node if n.op_type == "Conv"]
if a.stats:
    silu = convs[1].input[0]  # the second conv's input: the first conv's SiLU output
    dbg = onnx.load(pre); dbg.graph.output.append(onnx.helper.make_tensor_value_info(silu, onnx.TensorProto.FLOAT, None))
    path = os.path.join(tmp, "stats.onnx"); onnx.save(dbg, path)
    t = ort.InferenceSession(path).run([silu], {"images": letterbox(pets[0])})[0]
    print(f"first conv's SiLU output ({silu}, {t.shape}): min {t.min():.2f}, max {t.max():.2f}, median |x| {np.median(np.abs(t)):.3f}, "
          f"one u8 step over its range {(t.max() - t.min()) / 255:.3f}")

class Reader(CalibrationDataReader):
    def __init__(self): self.it = iter([{"images": letterbox(f)} for f in calib])
    def get_next(self): return next(self.it, None)

so = ort.SessionOptions(); so.intra_op_num_threads = 2
sessions = {"fp32": ort.InferenceSession(fp32, so)}
for name, method in [("int8 MinMax", CalibrationMethod.MinMax), ("int8 percentile 99.99", CalibrationMethod.Percentile)]:
    out = os.path.join(tmp, name.replace(" ", "_") + ".onnx")
    quantize_static(pre, out, Reader(), quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=method, per_channel=True,
                    **({"nodes_to_quantize": [convs[a.only_conv].name], "op_types_to_quantize": ["Conv"]} if a.only_conv is not None
                       else {"nodes_to_exclude": sorted(excl), "op_types_to_quantize": ["Conv"] if a.convs_only else None}),
                    extra_options={"CalibPercentile": 99.99} if method == CalibrationMethod.Percentile else {})
    sessions[name] = ort.InferenceSession(out, so)
X = [letterbox(f) for f in pets]
ref = [sessions["fp32"].run(None, {"images": x})[0][0] for x in X]
for name, s in sessions.items():
    outs = [s.run(None, {"images": x})[0][0] for x in X]
    passes = []
    for _ in range(3):
        t = time.perf_counter()
        for x in X:
            s.run(None, {"images": x})
        passes.append((time.perf_counter() - t) / len(X) * 1000)
    ms = float(np.median(passes))
    err = np.concatenate([np.abs(o[:, 4] * o[:, 5] - r[:, 4] * r[:, 5])[r[:, 4] * r[:, 5] > 0.3] for o, r in zip(outs, ref)])
    print(f"{name}: {ms:.1f} ms a frame (median of 3 passes), person score error on boxes > 0.3: mean {err.mean():.3f}")
