# @package _global_
# The synthetic scenes the CPU preset generates: 2000 scenes at 128 px. Chosen from
# ${preset}_${data}, so a folder dataset (data=detection_folder) gets no synth block.
data:
  synth:
    n: 2000
    image_size: 128
