"""Capture pipeline data: the per-hand record stream (:mod:`handkit.pipeline.records`)."""
