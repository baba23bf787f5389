# @package data
# RGB-D early fusion (paper B Table V, SPEC §3): (D', G, B).
fusion: fusion2
