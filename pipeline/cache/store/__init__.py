"""Where and how a version's bytes lie: storage backends (a folder or an fsspec URL), the shard
layout and its Zarr v3 files, checksums and the manifest.
"""
