"""Command-line entry points (Hydra apps for train/eval, argparse for report)."""
