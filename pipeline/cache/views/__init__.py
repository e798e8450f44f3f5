"""Views: what a view selects, and writing one without copying a shard."""
