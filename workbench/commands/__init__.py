"""One module per ``workbench`` subcommand (see ``workbench/cli.py``)."""

#: The order subcommands appear in ``workbench --help``: the day's workflow.
ORDER = ["sample", "script", "visemes", "downscale", "build", "db", "export", "synth", "evaluate", "gui"]
