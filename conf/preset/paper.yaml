# @package _global_
# Paper sizes and recipe (SPEC §4, §7): 256x256 crops, 2 hourglasses of 256 channels,
# batch 8, lr 1e-3, 100 epochs, x0.1 at epochs 30 and 60.
