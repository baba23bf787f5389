# FreiHAND official eval.py: scale-normalised Procrustes (reflections allowed), 0-50 mm, 100 steps.
task: pose3d            # refused for runs of another task
name: freihand_procrustes
alignment: procrustes
palm_root: false
keypoints: null
curve_mm: [0.0, 50.0, 100]
auc_mm: [[0.0, 50.0, 100], [20.0, 50.0, 15]]
min_valid_points: 1
