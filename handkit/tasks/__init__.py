"""LightningModules: one per task, each wrapping a network from handkit.models with its losses and metrics."""
