"""Draws a training log (log.csv of `python -m heightformer_ref.train fit`) as a
PNG loss curve: total loss and its parts against the iteration, with pillow only.

    .venv/bin/python scripts/plot_loss.py CKPT_DIR/log.csv docs/loss.png
"""
import csv
import sys

from PIL import Image, ImageDraw

COLOURS = {"total": (20, 20, 20), "task0.heatmap": (200, 40, 40), "task1.heatmap": (240, 140, 20),
           "task0.bbox": (40, 90, 200), "task1.bbox": (60, 170, 220), "height": (40, 150, 60)}


def main(src: str, dst: str) -> None:
    rows = list(csv.DictReader(open(src)))
    its = [int(r["iter"]) for r in rows]
    W, H, L, R, T, B = 720, 420, 60, 150, 30, 40
    im = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(im)
    ymax = max(float(r["total"]) for r in rows) * 1.05
    x = lambda i: L + (i - its[0]) / max(its[-1] - its[0], 1) * (W - L - R)
    y = lambda v: T + (1 - v / ymax) * (H - T - B)
    for k in range(6):
        v = ymax * k / 5
        d.line([(L, y(v)), (W - R, y(v))], fill=(225, 225, 225))
        d.text((8, y(v) - 6), f"{v:5.1f}", fill=(90, 90, 90))
    for k in range(5):
        i = its[0] + (its[-1] - its[0]) * k / 4
        d.text((x(i) - 10, H - B + 8), f"{int(i)}", fill=(90, 90, 90))
    d.text((W // 2 - 60, H - 18), "iteration (batch 4)", fill=(60, 60, 60))
    d.text((L, 8), "training loss, tiny on the synthetic DAIR-V2X-I train split", fill=(20, 20, 20))
    for n, (key, col) in enumerate(COLOURS.items()):
        pts = [(x(i), y(float(r[key]))) for i, r in zip(its, rows)]
        d.line(pts, fill=col, width=2 if key == "total" else 1)
        d.line([(W - R + 12, T + 14 + 18 * n), (W - R + 32, T + 14 + 18 * n)], fill=col, width=2)
        d.text((W - R + 38, T + 8 + 18 * n), key, fill=col)
    im.save(dst)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
