"""What a cache holds, summarized: its stats and the lineage of its versions and views."""
