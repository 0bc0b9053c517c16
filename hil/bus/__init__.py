"""Bus plumbing: configuration, the mapped I/O guard, the listen-only monitor.

Imports can, dbc; nothing of the rest-bus, runs or CLI.
"""
