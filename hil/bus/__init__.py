"""Bus plumbing: configuration, the mapped I/O guard, the listen-only monitor, and the
bench's service clients (``diag``: UDS tester on udsoncan; ``xcp_master``: XCP on pyxcp).

Imports can, dbc, the ECU's service tables (ecu_sim); nothing of the rest-bus, runs or CLI.
"""
