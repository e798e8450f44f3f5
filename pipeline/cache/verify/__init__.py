"""ftgn-prep verify: every checksum, every shard decoded and checked for consistency, and the index
and a view's sources.
"""
