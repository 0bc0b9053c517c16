"""What a run writes: signal traces and frame logs.

Imports can; nothing else of the bench.
"""
