"""Fault injection: fault specifications and the bus-level injector.

Imports can, dbc, hil.bus; nothing of runs or the CLI.
"""
