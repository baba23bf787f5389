# @package _global_
# Converge preset for 2 CPU cores: runs that finish inside an hour each and converge on the
# realistic synthetic data (data.synth.renderer=mesh): the per-task recipes live in
# preset_task/cpu_converge_<task>.yaml, the networks in preset_model/cpu_converge_<model>.yaml and
# the data in preset_data/cpu_converge_<data>.yaml. The shipped models (handkit/pretrained/, make
# pretrained) are trained with it. preset=cpu stays the minutes-long smoke preset.
# 3D pose (experiment=pose3d_*): preset_task/cpu_converge_pose3d.yaml says why preset=cpu's heatmaps
# stayed flat (scrambled 2D training targets, fixed in handkit/data/augment.py; sigma 1 on 16x16
# maps) and what each setting is for; its data: preset_data/cpu_converge_synth_crops.yaml (mesh
# renderer; the pose recipe was measured on the capsule renderer's crops).
defaults:
  - override /trainer: cpu
