# @package data
# RGB-D early fusion (paper B Table V, SPEC §3): RGB only.
fusion: rgb
