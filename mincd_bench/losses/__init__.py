"""Training losses: 2D3D-MATR's circle losses (the pose, keypoint and Chamfer terms live beside
them, and zero.py's zero attached to the graph that a skipped term returns)."""

from mincd_bench.losses.circle import CoarseCircleLoss, FineCircleLoss, MatrLoss, circle_loss

__all__ = ["CoarseCircleLoss", "FineCircleLoss", "MatrLoss", "circle_loss"]
