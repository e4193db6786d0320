"""One module per CLI subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. The CLI discovers them, so
a new subcommand needs no edit elsewhere. Commands hold no algorithms: they
parse, call the library, show progress and map errors to exit codes.
"""
