# Recorded pilot: a hand-record stream file (JSON Lines, handkit.capture.records, schema 1.1; 1.0 files still read).
name: recorded
path: ???
noise_mm: 0.0
dropouts: []
swaps: []
