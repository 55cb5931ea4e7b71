# Table 8 of the seed (tab:ab_4): computation efficiency. Runtime, parameters and memory of a training step
# come from `make bench` (results/bench/*.json, see mincd_bench/bench/reporting/measurements.py for the fields read),
# measured on this machine for the table's profile (the paper: RTX 3080, GPU memory). RR is the office-trained
# run of Table 1 averaged over the six other scenes (reused), printed in percent as the paper does.
table: 8
label: tab:ab_4
title: Computation efficiency (training step) and RR of each method
paper_caption: >-
  Computation efficiency analysis of the current methods. Diff. PnP, BPnPNet, and MinCD-Net are only used
  to supervise the backbone networks (not used in the inference stage), so that we record runtime and GPU
  memory in the training stage.
format: fraction3
settings:
  office: {train: {dataset: 7scenes, scenes: [office]}, test: {dataset: 7scenes, scenes: all}}
blocks:
  - id: efficiency
    corner: Methods
    rows:
      - {label: Baseline, method: matr}
      - {label: +Diff. PnP, method: diffpnp}
      - {label: +BPnPNet, method: bpnp}
      - {label: +MinCD-Net, method: mincd}
    columns:
      - {label: Runtime/ms, source: bench, bench: train_step_ms, metric: train_step_ms, format: int}
      - {label: Param/M, source: bench, bench: params, metric: params_m, format: million1}
      - {label: GPU memory/MB, source: bench, bench: peak_memory_mb, metric: gpu_memory_mb, format: int}
      - {label: RR, setting: office, metric: RR@0.05, scenes: [chess, fire, heads, pumpkin, kitchen, stairs], format: percent1}
