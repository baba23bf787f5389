# RHD as Minimal-Hand evaluates it: root middle MCP, prediction rescaled by the GT / predicted
# wrist -> middle-MCP bone ratio, AUC 20-50 mm in 15 thresholds.
task: pose3d            # refused for runs of another task
name: rhd_minimal_hand
alignment: root_ratio
palm_root: false
keypoints: null
curve_mm: [20.0, 50.0, 15]
auc_mm: [[20.0, 50.0, 15]]
min_valid_points: 1
