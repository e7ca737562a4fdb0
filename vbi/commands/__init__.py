"""The ``vbi`` command's subcommands, one module per concern; :mod:`vbi.cli` holds the parser table."""
