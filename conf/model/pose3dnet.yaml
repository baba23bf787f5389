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
# The paper does not size the FC inputs. Each regressor's part map (32x32 at a 256 crop) is
# average-pooled to fc_grid x fc_grid before the FCs: 4 keeps the part and hand regressors at
# 7.1 M weights (8 would make them 28.3 M, all read on every call, for 0.07 GFLOP; reports/perf.md).
fc_grid: 4
