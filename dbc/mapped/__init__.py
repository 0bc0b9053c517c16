"""Bring-your-own DBC: the mapping file, its resolution against a user's DBC, and the mapped codec.

Imports the contract core of dbc; nothing of the bench.
"""
