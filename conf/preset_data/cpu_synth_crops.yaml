# @package _global_
# The synthetic crops the CPU preset generates: 3000 crops at 128 px with palm / back views within
# 40 degrees (uniformly rotated hands need far more than minutes of CPU training to beat the mean
# pose). Chosen from ${preset}_${data}, so a folder dataset (data=pose3d_folder) gets no synth block.
data:
  synth:
    n: 3000
    image_size: 128
    max_tilt_deg: 40
