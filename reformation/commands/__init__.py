"""One module per ``reform`` sub-command: ``configure(parser)`` and ``run(args) -> int``."""
