# Synthetic RGB-D upper-body scenes with two hands and a body (handkit.data.synth), generated on first use.
# Any converted detection dataset works the same way: data.root=data/egohands data.synth=null.
_target_: handkit.data.detection_datamodule.DetectionDataModule
root: ${paths.data_dir}/synth_scenes_${data.synth.image_size}_n${data.synth.n}_s${data.synth.seed}${handkit_renderer_suffix:${data.synth.renderer}}
batch_size: 32
num_workers: 2
input_size: 512
classes: hand          # hand: one class, side from the body (DuHandLocNet) | sides: two classes left / right
max_hands: 32
fusion: rgb            # set by the fusion group (conf/fusion/*.yaml)
d_min: 400.0           # depth working range, mm (SPEC §3)
d_max: 2000.0
invalid_depth: far     # depth 0 -> far (dark after inversion) | near
augment:
  hflip: 0.5           # swaps side labels and left/right body keypoints
  scale: 0.2
  shift: 0.1
  color_jitter: 0.8
  noise: 0.2
  blur: 0.1
synth:
  n: 10000
  seed: 0
  image_size: 256
  renderer: capsule      # capsule: fast, flat-shaded; mesh: skinned hands, lights, shadows, clutter, camera noise
