"""Running the nodes: clocks, the closed loop, the standalone node processes, summaries, and
the batch runner of many runs (``pool``: in process, process pool, Dask).

Imports hil.env, hil.restbus, hil.bus, hil.io, hil.faults, ecu_sim.
"""
