"""Argoverse 2 motion-forecasting input: scenario parquet files and their local vector maps."""
