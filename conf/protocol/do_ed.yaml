# Dexter+Object / EgoDexter fingertips (Minimal-Hand global_align): the 5 tips only, frames with
# >= 2 valid tips, prediction moved to the GT tip centroid and scaled by the mean-distance ratio;
# AUC 20-50 mm in 15 thresholds. Use with data.min_kp3d=1 (fingertip-only annotations).
task: pose3d            # refused for runs of another task
name: do_ed_fingertips
alignment: centroid_scale
palm_root: false
keypoints: [4, 8, 12, 16, 20]
curve_mm: [20.0, 50.0, 15]
auc_mm: [[20.0, 50.0, 15]]
min_valid_points: 2
