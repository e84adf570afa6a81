"""Compares `heightformer eval` with the reference's evaluator on the same
DAIR-V2X-I predictions: every AP|R40 value (Vehicle, Pedestrian, Cyclist;
3D and BEV; easy, mid, hard) must agree within 0.01.

    .venv/bin/python scripts/eval_parity.py --gt ROOT --pred PRED/label_json --rust-report report.json [--ids FILE]

ROOT is a DAIR-V2X-I dataset root (label/camera JSON: boxes in the virtual-LiDAR
frame, 2D boxes in the image); PRED holds {id}.json prediction files in the same
format with a `score`, as `heightformer detect` writes them (label_json/); the
report is `heightformer eval --pred PRED --gt ROOT --out report.json`.
"""
import argparse
import json
import sys
from pathlib import Path

from heightformer_ref import evaluate as ev


def objects(path: Path, with_score: bool):
    out = []
    for o in json.loads(path.read_text()):
        d, loc, b = o["3d_dimensions"], o["3d_location"], o["2d_box"]
        h = float(d["h"])
        obj = {"name": o["type"],
               "box": [float(loc["x"]), float(loc["y"]), float(loc["z"]) - h / 2, float(d["l"]), float(d["w"]), h,
                       float(o["rotation"])],
               "bbox_height": float(b["ymax"]) - float(b["ymin"]),
               "truncated": int(float(o.get("truncated_state", 0))),
               "occluded": int(float(o.get("occluded_state", 0)))}
        if with_score:
            obj["score"] = float(o["score"])
        out.append(obj)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gt", required=True, type=Path)
    ap.add_argument("--pred", required=True, type=Path)
    ap.add_argument("--rust-report", required=True, type=Path)
    ap.add_argument("--ids", type=Path)
    a = ap.parse_args()
    ids = a.ids.read_text().split() if a.ids else sorted(p.stem for p in (a.gt / "label" / "camera").glob("*.json"))
    gt = {i: objects(a.gt / "label" / "camera" / f"{i}.json", False) for i in ids}
    det = {i: objects(a.pred / f"{i}.json", True) for i in ids if (a.pred / f"{i}.json").is_file()}
    py = ev.evaluate(gt, det, class_map=ev.DAIR_CLASS_MAP)
    rust = json.loads(a.rust_report.read_text())
    worst, rows = 0.0, 0
    print(f"{'class':11s} {'metric':6s} {'difficulty':10s} {'rust':>8s} {'python':>8s} {'diff':>8s}")
    for row in rust["ap"]:
        cls = {"Vehicle": "Car"}.get(row["class"], row["class"])
        metric = "3d" if row["metric"] == "ThreeD" else "bev"
        for i, diff in enumerate(("easy", "mid", "hard")):
            ours, theirs = row["ap"][i], py[cls][metric][diff]
            if ours is None:
                continue
            d = abs(ours - theirs)
            worst, rows = max(worst, d), rows + 1
            print(f"{row['class']:11s} {metric:6s} {diff:10s} {ours:8.3f} {theirs:8.3f} {d:8.4f}")
    print(f"{rows} values over {len(gt)} frames; largest difference {worst:.4f} AP")
    return 0 if worst < 0.01 and rows > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
