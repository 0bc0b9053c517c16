"""Campaigns: sweeps of calibration, vehicle, scenario, faults and seeds, judged by criteria.

``spec`` reads and checks the campaign file, ``resolve`` turns it into keyed runs,
``criteria`` is the pass/fail language, ``execute`` one run in a worker, ``results`` the
results.jsonl, ``outputs`` campaign.md, figures and junit.xml, ``runner`` ties them to the
executors of :mod:`hil.run.pool`. Imports hil.run, hil.faults, hil.env and below; nothing
of the report or the CLI.
"""
