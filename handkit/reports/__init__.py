"""Comparison tables and plots built from runs' metrics files, the papers' rows beside ours."""
