# Table 1 of the seed (tab:res_1): cross-scene generalisation on 7-Scenes.
# Train on one scene (chess, office or kitchen), test on all seven; AVG† = mean over the six unseen
# scenes (per scene first). RR at 0.05 m (the paper's default RR@X). Schema: mincd_bench/bench/reporting/specs.py.
table: 1
label: tab:res_1
title: Cross-scene generalisation on 7-Scenes (train on one scene, test on all seven)
paper_caption: >-
  I2P registration performance for cross-scene generalization on the 7-Scenes datasets. Here †
  represents the average metrics across the unseen scenes. MinCD-Net achieves higher IR and RR than
  other methods in most of scenes. Bold indicates the best performance.
format: fraction3
settings:
  chess:   {train: {dataset: 7scenes, scenes: [chess]},   test: {dataset: 7scenes, scenes: all}}
  office:  {train: {dataset: 7scenes, scenes: [office]},  test: {dataset: 7scenes, scenes: all}}
  kitchen: {train: {dataset: 7scenes, scenes: [kitchen]}, test: {dataset: 7scenes, scenes: all}}
variants:
  gt_1px: {overrides: [oracle.noise_px=1.0, oracle.outliers=0.0]}   # GT correspondences + 1 px noise
rows:
  - {label: P2-Net}
  - {label: MATR, method: matr}
  - {label: +Diff. PnP, method: diffpnp}
  - {label: +BPnPNet, method: bpnp}
  - {label: +MinCD-Net, method: mincd}
  - {label: Oracle (GT + 1 px noise), method: oracle, variant: gt_1px, reference: true}   # not in the paper: upper bound
paired: {control: matr}   # ΔIR, ΔRR vs MATR on the same test pairs, 95 % intervals (mincd-bench compare)
blocks:
  - id: chess-IR
    corner: IR
    cell: {setting: chess, metric: IR}
    columns:
      - {label: Chess→Chess, scene: chess}
      - {label: Chess→Fire, scene: fire}
      - {label: Chess→Heads, scene: heads}
      - {label: Chess→Office, scene: office}
      - {label: Chess→Pumpkin, scene: pumpkin}
      - {label: Chess→Kitchen, scene: kitchen}
      - {label: Chess→Stairs, scene: stairs}
      - {label: AVG†, scenes: [fire, heads, office, pumpkin, kitchen, stairs]}
  - id: chess-RR
    corner: RR
    cell: {setting: chess, metric: RR@0.05}
    columns:
      - {label: Chess→Chess, scene: chess}
      - {label: Chess→Fire, scene: fire}
      - {label: Chess→Heads, scene: heads}
      - {label: Chess→Office, scene: office}
      - {label: Chess→Pumpkin, scene: pumpkin}
      - {label: Chess→Kitchen, scene: kitchen}
      - {label: Chess→Stairs, scene: stairs}
      - {label: AVG†, scenes: [fire, heads, office, pumpkin, kitchen, stairs]}
  - id: office-IR
    corner: IR
    cell: {setting: office, metric: IR}
    columns:
      - {label: Office→Office, scene: office}
      - {label: Office→Chess, scene: chess}
      - {label: Office→Fire, scene: fire}
      - {label: Office→Heads, scene: heads}
      - {label: Office→Pumpkin, scene: pumpkin}
      - {label: Office→Kitchen, scene: kitchen}
      - {label: Office→Stairs, scene: stairs}
      - {label: AVG†, scenes: [chess, fire, heads, pumpkin, kitchen, stairs]}
  - id: office-RR
    corner: RR
    cell: {setting: office, metric: RR@0.05}
    columns:
      - {label: Office→Office, scene: office}
      - {label: Office→Chess, scene: chess}
      - {label: Office→Fire, scene: fire}
      - {label: Office→Heads, scene: heads}
      - {label: Office→Pumpkin, scene: pumpkin}
      - {label: Office→Kitchen, scene: kitchen}
      - {label: Office→Stairs, scene: stairs}
      - {label: AVG†, scenes: [chess, fire, heads, pumpkin, kitchen, stairs]}
  - id: kitchen-IR
    corner: IR
    cell: {setting: kitchen, metric: IR}
    columns:
      - {label: Kitchen→Kitchen, scene: kitchen}
      - {label: Kitchen→Chess, scene: chess}
      - {label: Kitchen→Fire, scene: fire}
      - {label: Kitchen→Office, scene: office}
      - {label: Kitchen→Heads, scene: heads}
      - {label: Kitchen→Pumpkin, scene: pumpkin}
      - {label: Kitchen→Stairs, scene: stairs}
      - {label: AVG†, scenes: [chess, fire, office, heads, pumpkin, stairs]}
  - id: kitchen-RR
    corner: RR
    cell: {setting: kitchen, metric: RR@0.05}
    columns:
      - {label: Kitchen→Kitchen, scene: kitchen}
      - {label: Kitchen→Chess, scene: chess}
      - {label: Kitchen→Fire, scene: fire}
      - {label: Kitchen→Office, scene: office}
      - {label: Kitchen→Heads, scene: heads}
      - {label: Kitchen→Pumpkin, scene: pumpkin}
      - {label: Kitchen→Stairs, scene: stairs}
      - {label: AVG†, scenes: [chess, fire, office, heads, pumpkin, stairs]}
