"""PyTorch reference for HeightFormer (BEVHeight + DMSC + VPF): model, export, stage dumps, ONNX, evaluation."""

__version__ = "0.1.0"
