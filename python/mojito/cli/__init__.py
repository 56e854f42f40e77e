"""The `mojito` command line (`mojito.cli.main`), one module per command."""
