#!/usr/bin/env bash
# The GPU checks in one run, on a machine with a GPU and Python's PyTorch but
# no Rust toolchain: the kernel and GPU-core tests on the GPU (both tunings),
# the frame bench for the shipped model and for heightformer_r101_dair
# (random weights, exported there), the kernel benches, and PyTorch eager on
# the same weights on the same GPU. scripts/gpu_pack.sh packs the binaries.
#
#   bash scripts/gpu_check.sh      # logs to $OUT (or ./gpu-out), one per step
#
# HEIGHTFORMER_ADAPTER picks the adapter (default: nvidia), TORCH_DEVICE
# PyTorch's device (default: cuda), R101_FRAMES the r101 frames (default 5).
set -uo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
out="${OUT:-$repo/gpu-out}"
mkdir -p "$out"
[ -f .gpu/bins.tar.xz ] || { echo "gpu_check: no .gpu/bins.tar.xz: run scripts/gpu_pack.sh and carry .gpu and .gl" >&2; exit 2; }

# A bare machine has the GPU's Vulkan driver but may lack the loader.
if ! ldconfig -p | grep -q 'libvulkan.so.1 '; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ]; then export VK_DRIVER_FILES="$icd"; fi

# The test binaries read fixtures from the checkout they were built in.
built="$(cat .gpu/root)"
if [ "$built" != "$repo" ] && [ ! -e "$built" ]; then
    mkdir -p "$(dirname "$built")" && ln -s "$repo" "$built"
fi
bin="$(mktemp -d)"
tar -xJf .gpu/bins.tar.xz -C "$bin"

export CI=true PYTHONPATH="$repo/python" HEIGHTFORMER_ADAPTER="${HEIGHTFORMER_ADAPTER:-nvidia}"
if [ -z "${XDG_RUNTIME_DIR:-}" ]; then
    export XDG_RUNTIME_DIR="$(mktemp -d)"
fi
# onnxruntime from the machine's Python, where there is one.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
    ort="$(python3 -c 'import onnxruntime, pathlib; print(next(pathlib.Path(onnxruntime.__file__).parent.glob("capi/libonnxruntime.so*")))' 2>/dev/null)" &&
        export ORT_DYLIB_PATH="$ort"
fi
device="${TORCH_DEVICE:-cuda}"
failed=0
step() {
    local name="$1"
    shift
    echo "== $name: $*"
    local t0=$SECONDS
    "$@" >"$out/$name.log" 2>&1
    local rc=$?
    echo "rc=$rc in $((SECONDS - t0)) s"
    tail -n 4 "$out/$name.log"
    [ "$rc" -eq 0 ] || failed=$((failed + 1))
}

command -v nvidia-smi >/dev/null && nvidia-smi -L
step adapters "$bin/heightformer" adapters
step lib_tests "$bin/lib_tests" --test-threads=1
step gpu_core "$bin/gpu_core" --test-threads=1
step frame_tiny env HEIGHTFORMER_BENCH_FRAMES=20 "$bin/frame" --bench
step frame_tiny_cold env MESA_SHADER_CACHE_DIR="$(mktemp -d)" __GL_SHADER_DISK_CACHE=0 HEIGHTFORMER_BENCH_FRAMES=1 "$bin/frame" --bench
step kernels "$bin/kernels" --bench "gemm|conv2d" --warm-up-time 1 --measurement-time 3
step torch_tiny python3 scripts/bench_compare.py --torch-only --device "$device" --frames 20
r101="$(mktemp -d)/r101"
step r101_export python3 -m heightformer_ref.export --random --config heightformer_r101_dair --out "$r101" --no-onnx
step frame_r101 env HEIGHTFORMER_WEIGHTS="$r101" HEIGHTFORMER_BENCH_FRAMES="${R101_FRAMES:-5}" "$bin/frame" --bench
step torch_r101 python3 scripts/bench_compare.py --torch-only --device "$device" --frames "${R101_FRAMES:-5}" --weights "$r101"
echo "gpu_check: $failed step(s) failed; logs in $out"
[ "$failed" -eq 0 ]
