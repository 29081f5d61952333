"""One module per `tpgp` subcommand; each defines ``add_arguments(parser)`` and ``run(args) -> int``."""
