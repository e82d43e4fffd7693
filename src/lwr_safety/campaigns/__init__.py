"""Seeded campaigns of many runs on the study engine."""
