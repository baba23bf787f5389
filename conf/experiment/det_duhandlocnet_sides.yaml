# @package _global_
# DuHandLocNet with two classes left / right: the class head gives the side where no FK hand
# point lies within the gate (SPEC §2 handedness).
defaults:
  - det_duhandlocnet
data:
  classes: sides
