"""Tables and figures from training and evaluation runs (the ``falcon-report`` subcommands)."""
