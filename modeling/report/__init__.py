"""The evaluation report of ``ftgn eval --report``: per-scene results, slices, failures, a page."""
