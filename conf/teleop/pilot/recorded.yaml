# Recorded pilot: a hand-record stream file (JSON Lines, handkit.pipeline.records, schema 1.0).
name: recorded
path: ???
noise_mm: 0.0
dropouts: []
swaps: []
