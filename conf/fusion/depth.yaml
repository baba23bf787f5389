# @package data
# RGB-D early fusion (paper B Table V, SPEC §3): inverted depth D' replicated to 3 channels.
fusion: depth
