"""The ``binpick`` command line: one console script, one module per subcommand."""
