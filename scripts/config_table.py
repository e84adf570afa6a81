"""The README's configuration table: for every named configuration, its size
(multiply-accumulates per frame, parameters, f32 megabytes of the export) and
the engine's frame time and peak GPU memory on this machine's adapter.

    .venv/bin/python scripts/config_table.py [CONFIG ...] [--frames N]

Each configuration is exported with random weights into a scratch folder and
timed by the frame bench (`HEIGHTFORMER_WEIGHTS=DIR cargo bench --bench
frame`), one configuration after another; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))

from heightformer_ref import configs, count, export  # noqa: E402


def default_names() -> list[str]:
    return [n for n in configs.CONFIGS if not n.startswith("micro") and n not in export.CONFIG_ALIASES]


def bench(weights: Path, frames: int) -> tuple[float, float]:
    """(median frame ms, peak GPU MiB) from the frame bench."""
    env = dict(
        os.environ,
        HEIGHTFORMER_WEIGHTS=str(weights),
        HEIGHTFORMER_BENCH_FRAMES=str(frames),
    )
    out = subprocess.run(
        ["cargo", "bench", "--quiet", "--bench", "frame"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    ms = float(re.search(r"median ([0-9.]+) ms", out).group(1))
    mib = float(re.search(r"peak GPU memory allocated: ([0-9.]+) MiB", out).group(1))
    return ms, mib


def describe(cfg: dict) -> tuple[str, str, str, str, str]:
    depth = cfg["backbone"]["depth"]
    img = f"{cfg['image']['height']}×{cfg['image']['width']}"
    v = cfg["voxel"]
    rng = f"{v['x'][1] - v['x'][0]:.1f} m"
    nx, ny = (
        round((v["x"][1] - v["x"][0]) / v["x"][2]),
        round((v["y"][1] - v["y"][0]) / v["y"][2]),
    )
    b = cfg["height_bins"]
    bins = f"{b['num']} in [{b['min']}, {b['max']}] m"
    return f"ResNet-{depth}", img, rng, f"{nx}×{ny} ({v['x'][2]} m)", bins


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("configs", nargs="*")
    ap.add_argument(
        "--frames",
        type=int,
        default=1,
        help="timed frames per configuration, after the first",
    )
    a = ap.parse_args(argv)
    names = a.configs or default_names()
    head = ["config", "backbone", "input", "range", "BEV grid", "height bins", "GMAC", "parameters", "f32 MB", "frame"]
    print("| " + " | ".join(head + ["peak GPU memory"]) + " |")
    print("|---" * (len(head) + 1) + "|")
    for name in names:
        cfg = configs.get_config(name)
        c = count.count(name)
        with tempfile.TemporaryDirectory(prefix=f"hf-{name}-") as tmp:
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "heightformer_ref.export",
                    "--no-onnx",
                    "--random",
                    "--config",
                    name,
                    "--out",
                    f"{tmp}/w",
                ],
                cwd=ROOT / "python",
                check=True,
                capture_output=True,
            )
            ms, mib = bench(Path(tmp) / "w", a.frames)
        cols = describe(cfg)
        print(
            f"| `{name}` | {' | '.join(cols)} | {c['gmac']:.0f} | {c['parameters'] / 1e6:.1f} M | {c['mb']:.0f} | "
            f"{ms / 1000:.1f} s | {mib / 1024:.2f} GiB |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
