"""``python -m lanebus.deploy.cli ...``: the `lanebus` command (how the launcher starts roles)."""

from lanebus.deploy.cli.commands import console_main

console_main()
