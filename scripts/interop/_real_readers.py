"""Makes the real readers importable beside hinflow's pinned torch; imported first by every script here.

These scripts run with PYTHONPATH set to the folder `make interop` fills (requirements-interop.txt, installed
--no-deps: LeRobot 0.4.4 asks for torch < 2.11, hinflow pins 2.13). LeRobot imports torchvision at module
level; the only torchvision wheels on the package index are CUDA builds, whose compiled operators cannot load
beside a CPU torch. torchvision's Python half works without them, but it registers fake kernels for two of
those operators unconditionally at import; declaring the two operators' schemas first lets it import. Nothing
of LeRobot's or torchvision's code is changed: their decoding goes through PyAV.
"""
import torch

for _op in ("nms", "qnms"):
    try:
        torch.library.define(f"torchvision::{_op}", "(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    except RuntimeError:  # already declared: torchvision's own operators loaded
        pass
