# CenterNet baseline (SPEC §2): DLA-34 + DLA-up/IDA-up neck to stride 4, center / size / offset heads.
_target_: handkit.models.create_model
name: centernet
num_classes: ${handkit_num_classes:${data.classes}}   # 1 for classes=hand, 2 for classes=sides
width: 1.0               # DLA-34 channel multiplier (1.0 = published)
head_channels: 256
input_size: ${data.input_size}
weights: null            # optional local timm dla34 checkpoint; nothing downloads
