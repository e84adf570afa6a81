#!/usr/bin/env bash
# Packs what a GPU machine without a Rust toolchain needs for the GPU checks
# (scripts/gpu_check.sh, run there): the kernel and GPU-core tests, the frame
# and kernel benches and the CLI, built here, and the Vulkan loader's Debian
# package. Both go to folders that git ignores and a device run carries:
#
#   scripts/gpu_pack.sh                 # here: .gpu/bins.tar.xz, .gl/libvulkan1*.deb
#   bash scripts/gpu_check.sh           # there, carrying .gpu and .gl
#
# The test binaries read their fixtures from the checkout they were built in
# (.gpu/root records it); gpu_check.sh links that path to its own checkout.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
for d in .gpu .gl; do
    grep -qx "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >>.git/info/exclude
done
rm -rf .gpu && mkdir -p .gpu .gl

# Every executable cargo builds for the checks, by target name and whether
# it is a test harness.
pick() {
    python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable"):
        print(m["target"]["name"], int(m["profile"]["test"]), m["executable"])'
}
stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
{
    cargo test --release --features onnxruntime --no-run --lib --test gpu_core --message-format=json
    cargo bench --features onnxruntime --no-run --bench frame --bench kernels --message-format=json
    cargo build --release --features onnxruntime --bin heightformer --message-format=json
} | pick | while read -r name test exe; do
    case "$name:$test" in
    heightformer:1) cp "$exe" "$stage/lib_tests" ;;
    heightformer:0) cp "$exe" "$stage/heightformer" ;;
    gpu_core:1) cp "$exe" "$stage/gpu_core" ;;
    frame:1 | frame:0) cp "$exe" "$stage/frame" ;;
    kernels:1 | kernels:0) cp "$exe" "$stage/kernels" ;;
    esac
done
for b in lib_tests gpu_core frame kernels heightformer; do
    [ -x "$stage/$b" ] || { echo "gpu_pack: no $b was built" >&2; exit 1; }
done
tar -cJf .gpu/bins.tar.xz -C "$stage" lib_tests gpu_core frame kernels heightformer
echo "$repo" >.gpu/root

# The loader alone: the device brings its driver (its ICD file).
if ! ls .gl/libvulkan1_*.deb >/dev/null 2>&1; then
    lists="$(mktemp -d)"
    mkdir -p "$lists/partial"
    o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists")
    apt-get "${o[@]}" update -qq
    (cd .gl && apt-get "${o[@]}" download libvulkan1)
    rm -rf "$lists"
fi
du -ch .gpu/* .gl/*.deb | tail -1
echo "carry .gpu and .gl, and run: bash scripts/gpu_check.sh"
