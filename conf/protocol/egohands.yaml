# Egohands detection (paper A Table 1 / paper B Table III): COCO AP@[.50:.95], AP@.5, AP@.75 over
# every annotated hand, plus the VOC-style AP@0.5 of the Egohands paper.
task: detection         # refused for runs of another task
name: egohands_coco
protocol: coco
