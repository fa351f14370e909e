"""HTML and Markdown reports from the results format."""
