# Synthetic RGB-D gesture crops (handkit.data.synth, kind=gestures: the presets in turn), generated
# on first use: the gesture classifier's embedded default data.
_target_: handkit.data.gesture_datamodule.GestureDataModule
root: ${paths.data_dir}/synth_gestures_${data.synth.image_size}_n${data.synth.n}_s${data.synth.seed}_tilt${data.synth.max_tilt_deg}${handkit_renderer_suffix:${data.synth.renderer}}
classes: synth_presets     # handkit.hand.gestures.CLASS_SETS: synth_presets | table2 | fingerspelling24 | paper_b33
batch_size: 64
num_workers: 2
input_size: 112            # paper B: 112 x 112
margin_px: 5.0             # the box grows by this much per side (paper B: 5 px)
gate_mm: 200.0             # depth gate width around the hand's median depth
subject_split: null        # null: the dataset's split column; {test: [E], val: null}: by subject
val_fraction: 0.1          # with subject_split.val null: training-subject frames held out for validation
cache_images: false
augment:
  hflip: 0.5
  scale: 0.1
  shift: 0.05
  color_jitter: 0.8
  noise: 0.2
  blur: 0.1
synth:
  n: 12000
  seed: 0
  kind: gestures
  image_size: 128
  max_tilt_deg: 30
  renderer: capsule      # capsule: fast, flat-shaded; mesh: skinned hands, lights, shadows, clutter, camera noise
