"""Live view and runtime stimulus: telemetry snapshots (UDP JSON), the control channel, the
session that serves both around a :class:`hil.bench.Bench`, and the ``hil monitor`` UI.

Imports hil.bench, hil.run and below (hil.run gets a publisher injected, never imports this).
"""
