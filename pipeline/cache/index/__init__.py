"""The scene index: its columns and definitions, and making it for a version or a view."""
