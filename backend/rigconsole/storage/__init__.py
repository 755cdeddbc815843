"""SQLite persistence: the event log (and, later, scans)."""
