"""CLI subcommands: each module has add_arguments(parser) and run(args) -> exit code.

Heavy imports (torch, matplotlib, the physics) happen inside run(), so --help is fast.
"""
