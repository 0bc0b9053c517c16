"""What a run writes and reads back: signal traces (CSV, MDF4) and frame logs.

Imports can, the contract (``dbc``: its DBC file and value tables) and, for MDF4 only,
asammdf (the ``mdf`` extra, loaded when an ``.mf4`` is written or read); nothing else of
the bench.
"""
