"""The scene explorer: one scene as a self-contained HTML page (page.py), from the template,
style and script shipped beside it as package data."""
