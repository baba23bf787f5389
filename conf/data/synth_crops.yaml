# Synthetic RGB-D hand crops (handkit.data.synth), generated on first use.
_target_: handkit.data.datamodule.Pose3DDataModule
root: ${paths.data_dir}/synth_crops_${data.synth.image_size}_n${data.synth.n}_s${data.synth.seed}_tilt${data.synth.max_tilt_deg}${handkit_renderer_suffix:${data.synth.renderer}}
batch_size: 8
num_workers: 2
input_size: 256
crop_enlarge: 1.2
root_joint: middle_mcp
scale_bone: middle_mcp_pip
cache_images: false
canonical_side: right    # mirror left hands into right hands (null: keep both sides)
min_kp3d: 21         # hands need this many annotated 3D joints (1: fingertip-only eval sets)
augment:
  hflip: 0.0
  scale: 0.1
  shift: 0.05
  color_jitter: 0.8
  noise: 0.2
  blur: 0.1
synth:
  n: 20000
  seed: 0
  kind: crops
  image_size: 256
  max_tilt_deg: null     # null: any hand orientation; a number: palm/back views within that tilt
  renderer: capsule      # capsule: fast, flat-shaded; mesh: skinned hands, lights, shadows, clutter, camera noise
