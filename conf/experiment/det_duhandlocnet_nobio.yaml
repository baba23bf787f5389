# @package _global_
# DuHandLocNet without the biological constraint loss (lambda_bio = 0): the ablation showing L_b's effect.
defaults:
  - det_duhandlocnet
task:
  loss:
    weights:
      lambda_bio: 0.0
