"""Building a dataset version: planning the shard tasks, the shard worker, the engines that run it
(local processes, Ray), the build lock and the version id.
"""
