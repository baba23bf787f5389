# Keep the run's own metric settings; single keys can still be overridden (protocol.alignment=procrustes).
task: null              # any task
name: null
alignment: null
palm_root: null
keypoints: null
curve_mm: null
auc_mm: null
min_valid_points: null
protocol: null          # detection: coco | oxford
small_hand_area: null
