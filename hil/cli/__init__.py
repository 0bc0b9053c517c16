"""`hil`: the command-line interface, one module per subcommand.

The top layer: may import every other part of the bench.
"""
