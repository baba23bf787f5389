# 3DHandPoseNet (paper A, SPEC §4). cascade=false is the ablation's baseline network.
_target_: handkit.models.create_model
name: pose3dnet
cascade: true
num_stacks: 2
channels: 256
hourglass_depth: 4
input_size: ${data.input_size}
part_channels: 128
fc_hidden: 512
dropout: 0.3
