# @package data
# RGB-D early fusion (paper B Table V, SPEC §3): 0.5 RGB + 0.5 D'.
fusion: fusion1
