"""A training run's folder: claiming it, what a run writes as it goes, and listing a folder of
runs.
"""
