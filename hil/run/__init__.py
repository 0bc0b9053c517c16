"""Running the nodes: clocks, the closed loop, the standalone node processes, summaries.

Imports hil.env, hil.restbus, hil.bus, hil.io, hil.faults, ecu_sim.
"""
