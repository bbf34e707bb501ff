"""One module per `rehearse` command: ``add_arguments(parser)`` and ``run(args) -> int``."""
