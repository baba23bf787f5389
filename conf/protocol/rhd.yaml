# RHD 3D (hand3d eval3d.py / eval_full.py): palm root, prediction scaled by the GT middle MCP->PIP
# bone and placed at the GT root; AUC 0-50 mm (20 thresholds) and the 20-50 mm AUC.
task: pose3d            # refused for runs of another task
name: rhd_hand3d
alignment: root_scale
palm_root: true
keypoints: null
curve_mm: [0.0, 50.0, 20]
auc_mm: [[0.0, 50.0, 20], [20.0, 50.0, 15]]
min_valid_points: 1
