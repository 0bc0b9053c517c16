from hil.cli.launch import run

raise SystemExit(run())
