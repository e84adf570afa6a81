"""The committed golden files (python/tests/golden, used by the engine's parity tests)
must still be what the reference produces."""

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from heightformer_ref import calib, dump, export, golden, preprocess
from heightformer_ref.model import as_float64

GOLDEN = Path(__file__).resolve().parent / "golden"

# Relative L2 below which a regenerated float32 stage equals its golden one.
SAME = 1e-5


def float64_stages(weights: Path, cam_name: str) -> dict:
    """The reference in float64 on a golden dump's inputs (the rounding yardstick)."""
    m = export.load_export(weights)
    cam = calib.to_reference(golden.cameras()[cam_name], m.cfg["height_reference"])
    x = preprocess.preprocess(dump.synthetic_image(), m.cfg, dtype=torch.float64)
    return dump.run_stages(as_float64(m), x, cam, torch.float64)


@pytest.mark.skipif(not GOLDEN.is_dir(), reason="no golden files")
def test_golden_files_are_current(tmp_path):
    """Same files, same stages, same values. PyTorch's float32 kernels round
    differently on different CPUs (AVX-512 and AVX2 order the sums
    differently), so a stage that differs by more than SAME is measured
    against the float64 reference: two float32 runs of the same code differ
    by at most the sum of their own rounding errors, so a drift within four
    times this run's error (the golden run's, made on another CPU, of the same
    size) is rounding; a change in the reference moves a stage far more."""
    golden.generate(tmp_path)
    yardsticks = {}
    for new in sorted(tmp_path.rglob("*.safetensors")):
        old = GOLDEN / new.relative_to(tmp_path)
        assert old.is_file(), f"missing golden {old}; regenerate with python -m heightformer_ref.golden"
        a, b = load_file(str(old)), load_file(str(new))
        assert set(a) == set(b), old
        for k in a:
            assert a[k].shape == b[k].shape, (old, k)
            if k == "boxes" or "weights" in str(old):
                torch.testing.assert_close(b[k], a[k], rtol=1e-4, atol=1e-5, msg=f"{old}:{k}")
                continue
            err = dump.rel_l2(b[k], a[k])
            if err < SAME:
                continue
            name, cam_name = new.name.split(".")[:2]
            assert new.parent.name == "dumps", f"{old}:{k} drifted, relative L2 {err:.2e}"
            if (name, cam_name) not in yardsticks:
                yardsticks[name, cam_name] = float64_stages(tmp_path / "weights" / name, cam_name)
            rounding = dump.rel_l2(b[k], yardsticks[name, cam_name][k])
            assert err <= 4 * rounding, (
                f"{old}:{k} drifted, relative L2 {err:.2e}, beyond float32 rounding "
                f"(this run against float64: {rounding:.2e})"
            )
