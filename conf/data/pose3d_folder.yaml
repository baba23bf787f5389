# Any converted unified-format dataset with 3D hand joints: data=pose3d_folder data.root=/path/to/dir
defaults:
  - synth_crops
  - _self_
root: ???
synth: null
