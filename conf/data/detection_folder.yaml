# Any converted unified-format dataset with hand boxes: data=detection_folder data.root=/path/to/dir
# (a missing folder is an error; nothing is generated).
defaults:
  - synth_scenes
  - _self_
root: ???
synth: null
