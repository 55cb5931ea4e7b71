"""Model parts: 2D3D-MATR's (point pyramid, KPConv-FPN, image backbone, transformer, matching) and
the variants' (MinCD-Net's 2D keypoint detectors and pose head, +BPnPNet's keypoints and feature
head)."""
