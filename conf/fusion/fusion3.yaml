# @package data
# RGB-D early fusion (paper B Table V, SPEC §3): RGB -> HSV, V replaced by D', -> RGB.
fusion: fusion3
