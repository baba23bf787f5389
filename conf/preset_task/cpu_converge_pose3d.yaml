# @package _global_
# 3DHandPoseNet that converges on 2 CPU cores inside an hour (preset=cpu_converge; the data it
# generates: preset_data/cpu_converge_synth_crops.yaml). The smoke preset's network (64x64 crops,
# 16x16 heatmaps, 32-channel hourglasses), trained with heatmap targets it can learn and 12x the steps.
#
# Why preset=cpu's heatmaps stayed flat (peak ~0.04 after 800 steps, 2D joints ~0.37 of the box off):
# 1. A bug, fixed in handkit/data/augment.py: the training augmentation's zoom / shift used a
#    reflecting border, for which albumentations 2.x returns each keypoint once per reflected tile
#    (N x tiles rows); apply_pipeline reshaped those rows into 21 joints, so nearly every training
#    crop's 2D joints (the heatmap targets) were other joints' reflected copies, mostly outside the
#    crop. The network learnt the only consistent answer, a nearly zero map. Validation and test
#    crops are not augmented, so their targets were right, and the 3D targets never went through
#    albumentations: only the heatmap supervision was scrambled. preset=cpu, 800 steps, test split:
#    heatmap peak 0.041 -> 0.19, 2D EPE 32.1 -> 18.1 px, PCK@0.2 0.25 -> 0.61, 3D 30.2 -> 29.5 mm.
# 2. sigma 1 heatmap px on 16x16 maps: each joint's target covers a few cells (energy pi sigma^2 = 3.1
#    of a 256-cell map), so an almost flat map stays nearly optimal for long. sigma 2 (8 crop px,
#    ~0.15 of the hand box) at 400 steps: peak 0.14 -> 0.54, 2D EPE 21.2 -> 13.1 px, PCK 0.48 -> 0.78,
#    3D 36.8 -> 32.3 mm (val). sigma 3 was worse (14.0 px, 36.0 mm), and the peak decoding
#    (codecs.heatmap.decode_heatmap_peaks) is sub-pixel whatever sigma is.
# Not the cause (400 steps, sigma 1, val): lambda_hm 1.0 instead of 0.1 (18.6 px, 3D worse 41.8 mm),
# heatmap loss alone (18.6 px), no augmentation (20.9 px), lr 1e-3 / 5e-3 (at sigma 2: 16.0 / 12.6 px).
# Every number here: one seed, the capsule renderer's 3000 crops with tilt <= 40 (preset=cpu's data),
# one core at one thread, 2D in image px of the 128 px images (the box's longer side ~87 px).
#
# How far it gets (sigma 2, lr 2e-3, x0.1 at 2200, same data): val 3D 35.3 / 28.6 / 24.7 / 24.1 /
# 20.6 mm at 400 / 800 / 1200 / 1600 / 2000 steps, 17.0 at 2400 after the drop; the test split at
# 2600 steps: 16.6 mm, PCK@0.2 0.971, 2D EPE 5.7 px (mean pose 46.8 mm); PCK@0.2 passed 0.95 at 2000.
# lr 4e-3 is ahead at 800 steps. Not run for 10000 steps here: the 2D target should be met with
# margin; 3D <= 12 mm is plausible, not assured (a power law through the constant-lr curve gives
# ~14 mm at 7000 steps, and the drop at 2200 took 18 % off). The mesh renderer's data
# (preset_data/cpu_converge_synth_crops.yaml) is harder and was not measured here.
data:
  input_size: 64
  batch_size: 32
  num_workers: 0
  cache_images: true   # 8000 crops of 64x64x3 bytes: ~100 MB
model:                 # as preset_task/cpu_pose3d.yaml: the wider channels=48 learnt more per step
  channels: 32         # (800 steps: 8.2 px, 26.9 mm) but took 1.46x as long per step, less per hour
  hourglass_depth: 3
  part_channels: 16
  fc_hidden: 128
  dropout: 0.1
  fc_grid: 8
task:
  channels_last: false
  codec:
    sigma: 2.0          # see 2. above
  # task.loss keeps the paper's weights (lambda_hm 0.1): at lr 4e-3, 800 steps, lambda_hm 0.05 gave
  # 10.3 px / 29.6 mm against 8.4 px / 26.3 mm (at lr 2e-3, 0.03 gave 26.5 mm against 28.6: one seed each)
  optimizer:
    lr: 4.0e-3          # 800 steps at sigma 2: 4e-3 gave 8.4 px / 26.3 mm, 2e-3 10.4 px / 28.6 mm (val)
    milestones: [7000, 9000]
    gamma: 0.1
    interval: step
trainer:
  max_steps: 10000      # 0.24-0.30 s a step on ONE core (measured, batch 32, the other core busy or not):
  val_check_interval: 1000  # 40-50 min of fitting; slower when another run shares the core
  # a safety net: fitting stops here on a slower or busier machine (then the test). The schedule is
  # in steps, so a run stopped before step 7000 never drops its lr: run it on free cores
  max_time: "00:00:54:00"
