# Dataset pilot: hand sequences of a unified-format dataset (handkit.capture.records.records_from_dataset).
name: dataset
root: ???
split: null
sequence: null
unknown_side: right
noise_mm: 0.0
dropouts: []
swaps: []
