"""The rest-bus node: the plant on the bus and the ECUs it emulates (TCU, EMS, inverter, BMS).

Imports plant, dbc, hil.env, hil.bus, hil.io.
"""
