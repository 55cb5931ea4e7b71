# The paper's sizes and schedule (2D3D-MATR / MinCD-PnP, 7-Scenes). Other profiles inherit this.
# Every key a run reads is here (its type and range: mincd_bench/schema.py). Pixel radii and
# thresholds ("px at 640 wide") are stated at this 640-wide scale in every profile file; the loader
# derives the value in use from data.image_size (mincd_bench/pixel_scale.py: x W/640, tau x
# (W/640)^2). A --set value is the value in use.
data:
  image_size: [480, 640]        # H, W fed to the network
  max_points: 30000             # fragment points kept (random subset when larger)
  matching_radius_3d: 0.0375    # GT pair: 3D distance < this (m)
  matching_radius_2d: 8.0       # GT pair: 2D distance < this (px at 640 wide)
  max_depth: 6.0                # m: depth beyond this reads as no depth when a pair is loaded
  image_normals: null           # the image's surface normals (model.inputs=paper): none (zero) | precomputed (frame-*.normal.png
                                # beside the frames, e.g. DSINE's) | rendered (the stand-in's exact maps) | depth (the
                                # frame's own depth); null = depth with paper inputs (DSINE's weights cannot be downloaded;
                                # rendered/depth are upper bounds on an RGB-only estimator), none with MATR's (docs/inputs.md)
  augment:
    rotation: 0.18137993642     # max angle (rad) = 0.1 * pi / sqrt(3), random axis through centroid
    translation_std: 0.05773502692  # N(0, (0.1/sqrt3)^2) per axis (m)
    jitter: 0.0025              # uniform +-2.5 mm per point
  num_workers: 2
train:
  epochs: 20
  batch_size: 1
  lr: 1.0e-4
  trunk_lr: null                # lr of a training that starts from a trunk (train.init not scratch); null = lr
  weight_decay: 1.0e-6
  lr_gamma: 0.95                # StepLR per epoch
  max_steps_per_epoch: null     # null = the whole train split
  val_max_pairs: null
  grad_clip: null
  init: scratch                 # scratch | a trunk file (results/trunk/matr-<profile>.pt) the MATR weights start from
  checkpoint_every_steps: 1000  # last.ckpt every N optimizer steps and at every epoch end, validation or not (a rerun
                                # resumes there, mid-epoch included); never part of a run's identity
pretrain:                       # `mincd-bench pretrain` (bench/running/pretrain.py): the MATR trunk on rooms no evaluation set has
  data: synthetic-pretrain      # or a prepared folder (its train split trains, its test split validates)
  epoch_steps: 400              # a pretraining epoch: validation, checkpoint and one lr step at its end
  lr_gamma: 0.98                # StepLR per pretraining epoch
  lr: null                      # the lr a session from the trunk file starts at (a warm restart); null = one
                                # lr_gamma step past the trunk's last lr (scratch: train.lr); last.ckpt keeps its own
  val_pairs_per_room: 3         # validation pairs per held-out room, evenly spread over its fragments
  rooms: null                   # A-B: train on rooms A..B of each style of synthetic-pretrain only (only they and
                                # the held-out rooms are rendered); null = every room (a prepared folder: every scene)
stage2:                         # the comparison's stage 2 (DESIGN.md 9, docs/comparison.md): every method from the same
                                # train.init, with its own losses on from step 0, for the same steps, pairs, seeds and lr
  enabled: false                # true (`run --stage2`): this section's schedule replaces train.epochs, max_steps_per_epoch,
                                # lr, trunk_lr, lr_gamma and each method's warm-up (mincd.epochs_factor 1, mincd.warmup_share 0,
                                # bpnp.warmup_share 0, diffpnp.start_epoch 0): the trunk stands for MinCD's first 20 epochs
  steps: null                   # optimizer steps, the same for every method (however many train pairs); null = train.epochs
                                # epochs of the whole train split (the paper's second 20 of MinCD's 40)
  val_every: null               # steps between validations (each: checkpoint, selection, one lr_gamma step); null = steps
                                # (steps null: one epoch); steps must be a multiple of it
  lr: null                      # lr of the trunk's weights; null = train.lr x train.lr_gamma^train.epochs (the paper's lr at
                                # epoch 20 of 40)
  own_lr: null                  # lr of a variant's own modules (not in the trunk: the pose head, BPnPNet's head); null = stage2.lr
  lr_gamma: null                # StepLR factor per validation interval; null = train.lr_gamma
eval:
  ir_threshold: 0.05            # m; IR counts only matches whose pixel has depth (official)
  pir_acceptance_overlap: 0.3   # PIR: a GT patch pair has min overlap > this (official acceptance_overlap)
  fmr_threshold: 0.1
  rr_thresholds: [0.05, 0.1]    # RMSE thresholds (m)
  ransac_iterations: 50000
  ransac_reprojection_px: 8.0   # px at 640 wide
  ransac_seed: 0
  test_max_pairs: null          # null = every test pair
model:
  inputs: null                  # matr = grey image minus its mean, constant-one point features (2D3D-MATR) | paper = RGB +
                                # normals (image 6 channels; points RGB + normals after MATR's one: 7); null = the method's:
                                # paper for mincd and matr_sn (the paper's MinCD-Net inputs), matr otherwise (docs/inputs.md)
  image:                        # ResNet-FPN, GroupNorm + LeakyReLU(0.2)
    in_channels: 1              # MATR's grey; model.inputs=paper makes it 6
    base_channels: 128
    coarse_channels: 512        # 1/8 map
    fine_channels: 128          # full-resolution map
  point:                        # KPConv-FPN (owned by models/kpconv.py, point_backbone.py)
    in_channels: 1              # MATR's ones; model.inputs=paper makes it 7
    num_stages: 4
    voxel_size: 0.025           # m, doubles per stage
    kernel_size: 15
    kpconv_radius: 2.5          # x voxel
    kpconv_sigma: 2.0           # x voxel
    init_channels: 64            # stage widths 128, 256, 512, 1024 (official)
    coarse_channels: 1024       # stage-4 nodes
    fine_channels: 128          # level 0
    neighbor_percentile: 0.8    # neighbour limits calibrated on the train set
    leaky_slope: 0.2            # vision3d's LeakyReLU default, used by the official point layers
    upsampling: interpolate     # official: inverse squared-distance over the upsampling neighbours | nearest
    kernel_jitter: true         # official per-layer kernel turn + noise (seeded by layer index here)
    kpconv_normalization: positive  # official: divide by #neighbours with feature sum > 0 | valid
  transformer:
    hidden_dim: 256
    num_heads: 4
    blocks: [self, cross, self, cross, self, cross]
    image_tokens: [24, 32]      # 1/8 map resized to this (H, W)
    output_dim: 256             # token width after the transformer (= patch feature width)
    fourier_length: 10          # Fourier embedding: [x, sin(2^k x), cos(2^k x)], k < 10 (no pi), official
    dropout: 0.0                # inside the transformer layers (official: none)
  fine_centering: false         # true: subtract each modality's mean fine feature before normalising (a switch
                                # against the early collapse onto one direction; official: false)
  matching:
    patch_scales: [[24, 32], [12, 16], [6, 8]]   # 1008 image patches
    max_patch_points: 128
    coarse_topk: 3              # official code: 3 / 0.75 / fine 1 in its RGB-D V2 experiment; 5 / 0.85 / fine 2 in its 7-Scenes one
    coarse_threshold: 0.75      # on the L2 distance of unit patch features (kept if <=)
    coarse_min_pairs: 96
    fine_topk: 1
    fine_threshold: 0.75        # on 0.5 * (cos + 1)
    patch_pixel_stride: 2       # an image patch's members: every 2nd row/column of its block (official)
    min_patch_points: 5         # a point patch needs more points than this to match (official)
    mask_image_patches_by_depth: true  # image patches without any depth pixel do not match (official)
loss:
  coarse: {positive_margin: 0.1, negative_margin: 1.4, positive_optimal: 0.1, negative_optimal: 1.4, log_scale: 40, positive_overlap: 0.3, negative_overlap: 0.2, weight: 1.0}
  fine: {positive_margin: 0.1, negative_margin: 1.4, positive_optimal: 0.1, negative_optimal: 1.4, log_scale: 24, max_correspondences: 256, positive_radius_3d: 0.0375, positive_radius_2d: 8.0, negative_radius_3d: 0.1, negative_radius_2d: 12.0, weight: 1.0, squared_distance: true}
  # fine.squared_distance: true = squared L2 (2 - 2 cos) of unit features, as official; false = L2
  # fine.positive_radius_2d / negative_radius_2d: px at 640 wide
  official_negative_mask: false # true = build the coarse negative mask from the min-overlap array as the official code does
oracle:                         # the `oracle` method: GT correspondences, perturbed
  noise_px: 0.0                 # Gaussian pixel noise sigma (px at 640 wide; the tables' --set gives it at the run's size)
  outliers: 0.0                 # share of correspondences replaced by uniform random pixels
diffpnp:                        # +Diff. PnP (methods/diffpnp.py): Eq. (4) through weighted EPnP + LM (implicit gradient)
  loss: pnp                     # pnp = Eq. (4) through the solver | epro = EPro-PnP's Monte-Carlo KL pose loss over the same solver
  epro_samples: 512             # epro: Monte-Carlo poses per sample (EPro-PnP's count)
  epro_proposal_scale: 1.0      # epro: proposal width x the Laplace approximation at the solver's pose
  alpha: 1.0                    # Eq. (4) weight; the paper gives no value
  pose_form: matrix             # ||T_hat - T||^2 as the squared Frobenius norm of the 4x4 difference | twist (se3_log)
  start_epoch: 0                # the paper adds Eq. (4) from the start
  min_correspondences: 4        # fewer fine matches -> the sample adds 0
  max_correspondences: null     # null = every fine match; N = keep the N highest-scoring
  huber: null                   # px; null = plain weighted least squares (Eq. 5)
  max_iterations: 50            # LM cap (a sample that hits it adds 0)
  max_error: null               # clip of each sample's squared pose error; null = none (paper)
mincd:                          # +MinCD-Net (Eqs. 10-16, Sec. 3.3.2); each official-demo difference is a switch, paper default
  score_threshold: 0.6703200460356393  # s_th = e^-0.4 on the score s_p = exp(-min_q d(f_q, f_p)) (d: L2 of unit fine features)
  keypoint_share: null          # null = K_P is {p : s_p >= s_th} (paper); a share in (0, 1] = K_P is that share of the pair's
                                # best-scored points (a per-pair quantile of s_p; cpu profile, docs/mincd-calibration.md)
  lambda_key: 0.2               # lambda_1 of Eq. 16 (L_key)
  lambda_chamfer: 1.0e-4        # lambda_2 of Eq. 16 (L_Chamfer)
  epochs_factor: 2.0            # MinCD trains 40 epochs = 2 x train.epochs
  warmup_share: 0.5             # lambda_1 = lambda_2 = 0 for this share of the epochs (the first 20 of 40)
  visibility_tolerance: 0.05    # m: Eq. 14's overlap and Table 5's GT set hold only points whose |z - depth| at their pixel is below this (data prepare's overlap rule)
  tau_px2: 5.0                  # tau of Eq. 14 (px^2 at 640 wide; Eq. 17 with RR 0.05 m, f 585, d_max 10 m)
  metric_radius_px: 3.0         # Table 5: precision/recall pixel threshold (px at 640 wide)
  detector: shi-tomasi          # shi-tomasi | fast | sift | superpoint | uniform (Table 7)
  num_keypoints: 1024           # M_0: "2D and 3D keypoints number is nearly 10^3" (Sec. 3.2.2)
  quality_level: 0.001          # Shi-Tomasi qualityLevel (the official demo's); the paper gives none
  min_distance_px: null         # keypoint spacing (px at 640 wide); null = 0.5 * sqrt(H * W / num_keypoints) ("uniformly distributed")
  fast_threshold: 10            # FAST intensity threshold (Table 7 only)
  superpoint_weights: null      # path to SuperPoint weights (.pth, public release layout); none are downloadable here
  superpoint_threshold: 0.015   # SuperPoint heatmap threshold (the public release's default)
  max_keypoints_3d: null        # cap on K_P fed to the pose head and L_Chamfer (evenly strided); null = all (paper)
  min_depth: 0.001              # m: 3D keypoints at or behind the camera under the head's T are left out of L_Chamfer
  test_pose: ransac             # ransac = the protocol's RANSAC-PnP (paper) | head = the pose head's T
  pose_head:
    dim: 128                    # keypoint features of the point-transformer layer (key/query/value 128-d)
    hidden: 128                 # MLP [256, 128] -> [128, 6]
    neighbors: 16               # kNN of the point-transformer layer (the official demo's 16)
    pool: mean                  # global pooling: mean (official demo; the paper gives none) | max
    bearings_only: false        # official demo difference: the 2D branch sees bearing vectors only, no image features
  official_score_thresholds: false  # true: s_th = 0.40 on the score for K_P/L_key and 0.35 for the Table 5 metrics
  official_weights: false       # true: lambda_1 = 1.0, lambda_2 = 1e-2 (a lambda set to 0 stays 0: the ablations still work)
  official_chamfer: false       # true: mean of unsquared distances per direction (paper Eq. 11: sum of squared)
  chamfer_reduction: sum        # sum = Eq. 11 | mean = each direction's mean of squared px (independent of the keypoint counts; results/bench/loss_scale-*.md)
  official_key_loss: false      # true: L_key = MSE of the score to the disk masks below (paper: IoU against the tau mask)
  official_key_disks_px: [1.0, 3.0]  # disk radii (px at 640 wide) of the official MSE keypoint loss
bpnp:                           # +BPnPNet (methods/bpnp.py): Sinkhorn + declarative RANSAC-PnP; official bpnpnet values unless noted
  keypoints: matches            # matches = distinct pixels / points of MATR's fine matches | patches = sampled from matched patch pairs
  max_keypoints: 1000           # per side (official trains on 1000-point sets); matches: best score first
  min_keypoints: 4              # fewer on a side -> the sample adds 0
  feature_head: none            # none = MATR's unit fine features | cne = BPnPNet's context-norm net on [feature, coords]
  head_width: 128               # cne only (official 128)
  head_depth: 12                # cne only (official 12 residual blocks)
  temperature: 0.1              # Sinkhorn mu on the L2 feature distances (official)
  sinkhorn_iterations: 100      # unrolled log-domain iterations (official: to a 1e-9 tolerance, declarative backward)
  sinkhorn_backward: fused      # fused = the unrolled gradient by a hand-written reverse pass, O(m n) memory (at m = n = 1000: 3.7 s vs checkpoint's 5.0 s, results/bench/sinkhorn_memory.md) | checkpoint = torch.utils.checkpoint per iteration | autograd = keep all (+784 MiB per sample at m = n = 1000)
  correspondence_weight: 1.0    # weight of sum (1 - 2C) P (official 1)
  gamma: 1.0                    # weight of the pose terms once on (official 1)
  warmup_share: 0.5             # pose terms from epoch floor(share * epochs); the paper gives none (MinCD's 20 of 40 mirrored)
  max_rotation: 1.5707963267948966  # clip of the rotation error, rad (official pi/2)
  max_translation: 1.0          # clip of the translation error, m (official 1.0)
  ransac_topk: null             # matches given to the RANSAC start; null = official min(1000, round(1.5 m)), >= 10
  ransac_threshold: 0.01        # RANSAC-P3P inlier threshold in normalised image coordinates (official)
  ransac_iterations: 1000       # (official)
  ransac_seed: 0                # cv2.setRNGSeed before each start (official: unseeded)
  max_iterations: 100           # LM cap on the weighted angular cost (official: L-BFGS, <= 100 iterations)
  max_jacobian_norm: 100.0      # clip of each implicit-gradient column (official 100); null = none
trainer:                        # where and how Lightning runs (mincd_bench/bench/running/trainer_settings.py); --accelerator etc. set these
  accelerator: auto             # auto | cpu | gpu | cuda | mps
  devices: auto                 # auto (CPU: 1; GPUs: every visible one) | N | "0,2"
  num_nodes: 1
  strategy: auto                # auto | ddp | ddp_find_unused_parameters_true | ... (script-launched: no *_spawn)
  precision: "32"               # 32 | 16-mixed | bf16-mixed
  loggers: [csv]                # csv (always) | tensorboard | wandb (offline); not part of the run id
