import pytest

pytest.importorskip("onnxruntime")

from heightformer_ref import export, onnx_export  # noqa: E402


@pytest.mark.parametrize("name", ["micro_basic", "micro_bottleneck", "micro_plain"])
def test_onnx_matches_pytorch(micro_exports, tmp_path, name):
    _, wdir = micro_exports(name)
    m = export.load_export(wdir)
    path = tmp_path / f"{name}.onnx"
    names = onnx_export.export_onnx(m, path)
    errs = onnx_export.check_onnx(m, path, onnx_export.example_inputs(m.cfg, seed=7))
    assert set(errs) == set(names)
    assert max(errs.values()) <= 1e-5, errs


def test_onnx_graph_ops(micro_exports, tmp_path):
    import onnx

    _, wdir = micro_exports("micro_basic")
    path = tmp_path / "m.onnx"
    onnx_export.export_onnx(export.load_export(wdir), path)
    g = onnx.load(str(path))
    ops = {n.op_type for n in g.graph.node}
    assert {"DeformConv", "GridSample", "ScatterElements"} <= ops
    assert g.opset_import[0].version >= 16
    assert [i.name for i in g.graph.input] == list(onnx_export.INPUTS)


def test_export_writes_the_graph_beside_the_weights_and_drops_a_stale_one(tmp_path, capsys):
    out = tmp_path / "w"
    assert export.main(["--random", "--config", "micro_basic", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "model.onnx", "model.safetensors"]
    assert "model.onnx" in capsys.readouterr().out
    # The graph carries the exported (folded) weights: onnxruntime on it matches them.
    m = export.load_export(out)
    errs = onnx_export.check_onnx(m, out / "model.onnx", onnx_export.example_inputs(m.cfg, seed=3))
    assert max(errs.values()) <= 1e-5, errs
    # Other weights without a graph: the old graph must not stay beside them.
    assert export.main(["--random", "--config", "micro_basic", "--seed", "5", "--no-onnx", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "model.safetensors"]
