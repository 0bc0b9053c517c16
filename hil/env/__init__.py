"""The driving environment: drive cycles, the driver model, the shift strategy and scenarios.

Pure: imports plant (for vehicle data) and nothing of can, time or the bus.
"""
