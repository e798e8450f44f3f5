"""Reading a version or view: where its shards are read from, and the split reader that yields
scene records.
"""
