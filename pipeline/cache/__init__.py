"""The shard cache, by job: build (plan, shard worker, engines, lock, version id), store
(backends, the shard layout and its Zarr v3 files, checksums, manifest), read, index, views,
verify and summary (stats, lineage)."""
