"""The paper's cases as a Markdown report: runs, text, figures, modal tables.

Imports everything below the CLI.
"""
