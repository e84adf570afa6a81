"""Frame time of one model in one run, side by side: the engine (`cargo bench
--bench frame`, on the adapter the environment picks: lavapipe on a machine
without a GPU), the PyTorch reference on the CPU, and onnxruntime on the CPU,
the latter two with as many threads as there are cores.

    .venv/bin/python scripts/bench_compare.py [--weights DIR] [--frames 5]
    python scripts/bench_compare.py --torch-only --device cuda [--weights DIR]

`--torch-only` times PyTorch alone, eager, on `--device` (a GPU machine
without the Rust build: scripts/gpu_check.sh); each frame copies its inputs
to the device, as the engine uploads its image.

All three compute the whole network on the same input; the engine's figure
also includes decoding and NMS (a few milliseconds on the host). Times on a
shared machine drift, so compare the ratios of one run.
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "python"))

import torch  # noqa: E402

from heightformer_ref.export import load_export  # noqa: E402
from heightformer_ref.onnx_export import OnnxWrapper, example_inputs, export_onnx  # noqa: E402


def timed(fn, frames: int, sync=lambda: None) -> list[float]:
    fn()  # warm-up: allocation, kernel selection
    sync()
    out = []
    for _ in range(frames):
        t = time.perf_counter()
        fn()
        sync()
        out.append(time.perf_counter() - t)
    return out


def engine(weights: Path, frames: int) -> tuple[list[float], str]:
    env = dict(os.environ, HEIGHTFORMER_WEIGHTS=str(weights), HEIGHTFORMER_BENCH_FRAMES=str(frames))
    r = subprocess.run(
        ["cargo", "bench", "--quiet", "--bench", "frame"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    text = r.stdout + r.stderr
    if r.returncode != 0:
        raise SystemExit(f"cargo bench --bench frame failed:\n{text[-2000:]}")
    m = re.search(r"frame time over \d+ frames: mean ([\d.]+) ms, median ([\d.]+) ms", text)
    adapter = re.search(r"adapter: (.*)", text)
    if not m:
        raise SystemExit(f"no frame time in the bench output:\n{text[-2000:]}")
    return [float(m.group(1)) / 1e3, float(m.group(2)) / 1e3], adapter.group(1) if adapter else "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", type=Path, default=ROOT / "weights" / "heightformer-tiny-synth")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--torch-only", action="store_true", help="time PyTorch alone (no engine, no onnxruntime)")
    ap.add_argument("--device", default="cpu", help="PyTorch's device with --torch-only (cpu, cuda)")
    a = ap.parse_args(argv)
    if a.device != "cpu" and not a.torch_only:
        ap.error("--device needs --torch-only: the engine and onnxruntime are timed against PyTorch on the CPU")
    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)

    model = load_export(a.weights).eval()
    inputs = example_inputs(model.cfg)
    wrapper = OnnxWrapper(model).eval()
    rows = []
    if a.torch_only:
        dev = torch.device(a.device)
        wrapper = wrapper.to(dev)
        sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
        with torch.no_grad():
            t = timed(lambda: wrapper(*(x.to(dev) for x in inputs)), a.frames, sync)
        where = torch.cuda.get_device_name(dev) if dev.type == "cuda" else f"CPU, {threads} threads"
        print(
            f"{a.weights.name}: PyTorch {torch.__version__} eager ({where}), {a.frames} frames: "
            f"mean {statistics.mean(t):.4f} s, median {statistics.median(t):.4f} s, min {min(t):.4f} s"
        )
        return 0
    with torch.no_grad():
        t = timed(lambda: wrapper(*inputs), a.frames)
    rows.append((f"PyTorch {torch.__version__} (CPU, {threads} threads)", statistics.mean(t), statistics.median(t)))

    try:
        import onnxruntime as ort
    except ImportError:
        ort = None
    if ort is not None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.onnx"
            export_onnx(model, path, inputs)
            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
            feed = {i.name: x.numpy() for i, x in zip(sess.get_inputs(), inputs)}
            t = timed(lambda: sess.run(None, feed), a.frames)
        rows.append(
            (f"onnxruntime {ort.__version__} (CPU, {threads} threads)", statistics.mean(t), statistics.median(t))
        )

    (mean, median), adapter = engine(a.weights, a.frames)
    rows.insert(0, (f"heightformer engine ({adapter.split(' (')[0]})", mean, median))

    cfg = model.cfg["image"]
    print(f"{a.weights.name}: {cfg['width']}x{cfg['height']} input, {a.frames} frames each; adapter: {adapter}")
    print(f"{'':52s} {'mean s':>8s} {'median s':>9s} {'vs engine':>10s}")
    for name, mean_s, median_s in rows:
        print(f"{name:52s} {mean_s:8.3f} {median_s:9.3f} {mean_s / rows[0][1]:9.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
