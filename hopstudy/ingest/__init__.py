"""The raw-format readers: one pure file parser per format and kind detection. They take bytes or
paths and return typed values; they never touch the warehouse (the ingest stage stores what they read)."""
