"""Each layer's activation is stated once (layers.tag): the manifest's `activation` of every
layer must be what the forward pass applies to that layer's output, and nothing else."""

import json

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten

from heightformer_ref import export
from heightformer_ref.backbone import BasicBlock, Bottleneck
from heightformer_ref.calib import synthetic_camera
from heightformer_ref.layers import RESIDUAL_ACT

ACT_FUNCS = {
    "relu": {F.relu, torch.relu, torch.Tensor.relu},
    "sigmoid": {torch.sigmoid, F.sigmoid, torch.Tensor.sigmoid},
    "gelu": {F.gelu},
}
ANY_ACT = set().union(*ACT_FUNCS.values())


class Trace(TorchFunctionMode):
    """Every torch function called, in order, with its tensor inputs and output (kept alive, so
    tensors can be matched by identity)."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        ins = [t for t in tree_flatten((args, kwargs or {}))[0] if isinstance(t, torch.Tensor)]
        self.calls.append((func, ins, out))
        return out


@pytest.mark.parametrize("name", ["micro_basic", "micro_bottleneck"])
def test_forward_applies_the_exported_activation(micro_exports, name):
    _, wdir = micro_exports(name)
    man = json.loads((wdir / "manifest.json").read_text())
    # BN folded, as the engine runs it: a layer's activation follows the layer itself
    m = export.load_export(wdir)
    assert not [n for n, x in m.named_modules() if isinstance(x, (nn.ReLU, nn.GELU, nn.Sigmoid, nn.SiLU))]
    weighted = [e for e in man["layers"] if e["op"] in ("conv2d", "conv_transpose2d", "deform_conv2d", "linear")]
    assert all("activation" in e for e in weighted)
    layers = {e["name"]: e["activation"] for e in weighted}
    blocks = [n for n, x in m.named_modules() if isinstance(x, (BasicBlock, Bottleneck))]
    assert blocks

    trace = Trace()
    outs = {}  # module name -> (its output, number of calls traced when it was returned)

    def hook(_mod, _inp, out, n):
        outs.setdefault(n, (out, len(trace.calls)))  # returns None: the output stays as it is

    for n in [*layers, *blocks]:
        m.get_submodule(n).register_forward_hook(lambda mod, inp, out, n=n: hook(mod, inp, out, n))
    H, W = m.cfg["image"]["height"], m.cfg["image"]["width"]
    image = torch.randn(1, 3, H, W, generator=torch.Generator().manual_seed(0))
    with torch.no_grad(), trace:
        m(image, synthetic_camera().with_resize(H, W).mats())
    assert set(outs) == set(layers) | set(blocks)

    for n, a in layers.items():
        y, start = outs[n]
        first = next((f for f, ins, _ in trace.calls[start:] if any(t is y for t in ins)), None)
        if a == "none":
            assert first not in ANY_ACT, f"{n}: exported without activation, forward applies {first}"
        else:
            assert first in ACT_FUNCS[a], f"{n}: exported with {a}, forward applies {first} first"
    for n in blocks:  # the ReLU after the residual add, the one activation not tagged on a layer
        y, _ = outs[n]
        producer = next(f for f, _, o in trace.calls if o is y)
        assert producer in ACT_FUNCS[RESIDUAL_ACT], f"{n}: block output comes from {producer}"
        last = "conv3" if isinstance(m.get_submodule(n), Bottleneck) else "conv2"
        assert layers[f"{n}.{last}"] == "none", n
