"""Pure, batch-first geometry on tensors (torch; camera.py and pixel_point_pairs.is_gt_pair also
accept numpy arrays)."""
